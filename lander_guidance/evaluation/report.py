"""The paper's tables from evaluation summaries, in Markdown, beside the paper's own values.

Pure formatting: the summaries come from ``evaluation.offline.evaluate_policy`` (one per problem); the
paper's values are transcribed from its tables (Sánchez-Sánchez & Izzo 2018, tables "Performance of the
DNN-driven trajectories" and "... outside of A").
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class PaperTrajectoryRow:
    """One row of the paper's trajectory table: success [%], distances (m, m/s, deg, deg/s), optimality [%]."""

    success_percent: float
    distance_r: float
    distance_v: float
    distance_theta_deg: float | None
    distance_omega_deg_s: float | None
    optimality_percent: float


PAPER_TRAJECTORY_TABLE = {
    'quad-qc': PaperTrajectoryRow(success_percent=100.0, distance_r=0.014, distance_v=0.027, distance_theta_deg=0.36,
                                  distance_omega_deg_s=None, optimality_percent=1.82),
    'quad-toc': PaperTrajectoryRow(success_percent=100.0, distance_r=0.016, distance_v=0.028, distance_theta_deg=0.48,
                                   distance_omega_deg_s=None, optimality_percent=1.12),
    'ssc-qc': PaperTrajectoryRow(success_percent=100.0, distance_r=0.40, distance_v=0.052, distance_theta_deg=None,
                                 distance_omega_deg_s=None, optimality_percent=0.24),
    'ssc-moc': PaperTrajectoryRow(success_percent=100.0, distance_r=2.47, distance_v=0.12, distance_theta_deg=None,
                                  distance_omega_deg_s=None, optimality_percent=0.45),
    'rwsc-qc': PaperTrajectoryRow(success_percent=100.0, distance_r=0.29, distance_v=0.044, distance_theta_deg=0.20,
                                  distance_omega_deg_s=None, optimality_percent=0.40),
    'rwsc-moc': PaperTrajectoryRow(success_percent=98.3, distance_r=2.90, distance_v=0.073, distance_theta_deg=0.31,
                                   distance_omega_deg_s=None, optimality_percent=0.72),
    'tvr-qc': PaperTrajectoryRow(success_percent=99.0, distance_r=1.10, distance_v=0.066, distance_theta_deg=0.06,
                                 distance_omega_deg_s=0.0075, optimality_percent=0.38),
    'tvr-moc': PaperTrajectoryRow(success_percent=95.0, distance_r=1.95, distance_v=0.094, distance_theta_deg=0.012,
                                  distance_omega_deg_s=0.0054, optimality_percent=0.33),
}

_HEADER = ('| problem | | success | r [m] | v [m/s] | θ [deg] | ω [deg/s] | optimality error | landings |\n'
           '|---|---|---|---|---|---|---|---|---|\n')


def _number(value: float | None, digits: int = 3) -> str:
    return '-' if value is None else f'{value:.{digits}g}'


def _our_cells(summary: dict, paper: PaperTrajectoryRow, *, omega: bool, median: bool) -> str:
    """This project's cells of a row: success, distances (θ only where the paper has it), optimality, landings."""
    optimality = summary['optimality_error']
    shown = '-' if optimality is None else f'**{100 * optimality:.2f} %**'
    if median and optimality is not None:
        shown += f" (median {100 * summary['optimality_error_median']:.2f} %)"
    theta = _number(summary['distance_theta_deg']) if paper.distance_theta_deg is not None else '-'
    cells = [f"**{100 * summary['success_rate']:.1f} %**", _number(summary['distance_r']),
             _number(summary['distance_v']), theta]
    if omega:
        cells.append(_number(summary.get('distance_omega_deg_s')))
    return ' | '.join(cells + [shown, str(summary['n'])])


def _paper_cells(paper: PaperTrajectoryRow, *, omega: bool) -> str:
    cells = [f'{paper.success_percent:.1f} %', _number(paper.distance_r), _number(paper.distance_v),
             _number(paper.distance_theta_deg)]
    if omega:
        cells.append(_number(paper.distance_omega_deg_s))
    return ' | '.join(cells + [f'{paper.optimality_percent:.2f} %', '1000'])


def trajectory_table(summaries: dict[str, dict]) -> str:
    """Markdown: per problem, this project's row (mean distances over all landings, mean optimality error over
    the successful ones, with its median) above the paper's."""
    lines = [_HEADER]
    for name, paper in PAPER_TRAJECTORY_TABLE.items():
        if name in summaries:
            lines.append(f'| **{name}** | this project | '
                         f'{_our_cells(summaries[name], paper, omega=True, median=True)} |\n')
        lines.append(f'| {name} | paper | {_paper_cells(paper, omega=True)} |\n')
    return ''.join(lines)


GENERALISATION_PROBLEMS = ('quad-qc', 'ssc-moc', 'rwsc-moc')
# paper, table "Performance of the DNN-driven trajectories outside of A" (its SSC-MOC row for A repeats SSC-QC's
# figures of the trajectory table; kept as printed)
PAPER_GENERALISATION_TABLE = {
    ('quad-qc', 'A1'): PaperTrajectoryRow(success_percent=84.4, distance_r=0.036, distance_v=0.077,
                                          distance_theta_deg=0.34, distance_omega_deg_s=None, optimality_percent=3.53),
    ('quad-qc', 'A2'): PaperTrajectoryRow(success_percent=75.0, distance_r=0.29, distance_v=0.21,
                                          distance_theta_deg=1.63, distance_omega_deg_s=None, optimality_percent=5.59),
    ('ssc-moc', 'A1'): PaperTrajectoryRow(success_percent=88.8, distance_r=27.71, distance_v=0.29,
                                          distance_theta_deg=None, distance_omega_deg_s=None, optimality_percent=0.64),
    ('ssc-moc', 'A2'): PaperTrajectoryRow(success_percent=57.8, distance_r=521.44, distance_v=1.741,
                                          distance_theta_deg=None, distance_omega_deg_s=None, optimality_percent=1.31),
    ('rwsc-moc', 'A1'): PaperTrajectoryRow(success_percent=57.9, distance_r=9.34, distance_v=0.28,
                                           distance_theta_deg=0.35, distance_omega_deg_s=None, optimality_percent=1.13),
    ('rwsc-moc', 'A2'): PaperTrajectoryRow(success_percent=34.9, distance_r=9.48, distance_v=1.72,
                                           distance_theta_deg=0.58, distance_omega_deg_s=None, optimality_percent=0.86),
}

_GENERALISATION_HEADER = ('| problem | area | | success | r [m] | v [m/s] | θ [deg] | optimality error | landings |\n'
                          '|---|---|---|---|---|---|---|---|---|\n')


def generalisation_table(summaries: dict[tuple[str, str], dict]) -> str:
    """Markdown: per problem and extension (A1, A2), this project's row above the paper's."""
    lines = [_GENERALISATION_HEADER]
    for (name, area), paper in PAPER_GENERALISATION_TABLE.items():
        if (name, area) in summaries:
            lines.append(f'| **{name}** | {area} | this project | '
                         f'{_our_cells(summaries[name, area], paper, omega=False, median=False)} |\n')
        lines.append(f'| {name} | {area} | paper | {_paper_cells(paper, omega=False)} |\n')
    return ''.join(lines)


_AFTER_TARGET_HEADER = ('| problem | entered at [s] | observed after [s] | held in the tolerances [s] | '
                        'max \\|r\\| [m] | final \\|r\\| [m] | max \\|v\\| [m/s] | thrust / weight: mean (min-max) | '
                        'mass spent [kg] |\n|---|---|---|---|---|---|---|---|---|\n')


def after_target_table(figures: dict[str, dict]) -> str:
    """Markdown: per problem, the figures of ``after_target.AfterTarget`` (as a dict)."""
    lines = [_AFTER_TARGET_HEADER]
    for name, f in figures.items():
        if f['entered_at_s'] is None:
            lines.append(f'| {name} | never | {f["observed_s"]:.1f} | 0 | - | - | - | - | - |\n')
            continue
        lines.append(
            f"| {name} | {f['entered_at_s']:.2f} | {f['observed_s']:.1f} | {f['held_s']:.1f} | "
            f"{_number(f['position_error_max_m'])} | {_number(f['position_error_final_m'])} | "
            f"{_number(f['speed_max_m_s'])} | {f['thrust_to_weight_mean']:.3f} "
            f"({f['thrust_to_weight_min']:.3f}-{f['thrust_to_weight_max']:.3f}) | "
            f"{_number(f['mass_spent_kg'], 4)} |\n")
    return ''.join(lines)
