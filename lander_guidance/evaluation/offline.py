"""Many guided landings (the DNN, or a baseline law) from random initial states, each against its optimal trajectory."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.learning.policy import load_policy
from lander_sim.dispersions import DispersionSet, landing_seed
from lander_sim.problems import get_problem

_worker: dict = {}


def draw_initial_states(*, problem_name: str, n: int, seed: int | np.random.SeedSequence,
                        area_level: int = 0) -> np.ndarray:
    """``n`` states from ``seed``: uniform in the initialization area A (``area_level`` 0), or uniform in the
    extension A_level less A_(level-1) (``Problem.extended_area``, the paper's generalisation areas)."""
    problem = get_problem(problem_name)
    rng = np.random.default_rng(seed)
    lower, upper = problem.extended_area(area_level)
    if area_level == 0:
        return rng.uniform(lower, upper, size=(n, problem.model.n_state))
    inner_lower, inner_upper = problem.extended_area(area_level - 1)
    states = np.empty((0, problem.model.n_state))
    while states.shape[0] < n:
        batch = rng.uniform(lower, upper, size=(4 * n, problem.model.n_state))
        inside = np.all((batch >= inner_lower) & (batch <= inner_upper), axis=1)
        states = np.vstack((states, batch[~inside]))
    return states[:n]


def walk_initial_states(*, path: str | Path, problem_name: str, n: int, seed: int) -> np.ndarray:
    """``n`` initial states (SI) of the validation trajectories of the dataset at ``path``, drawn without
    replacement from ``seed``: states reached by random walks, as the data's own walks reach them (for TVR,
    from a vertical descent, where the walks do not fill A). ``DatasetError`` for a missing or foreign file,
    ``ValueError`` when it holds fewer than ``n`` trajectories."""
    from lander_guidance.data.store import DatasetError, read_attrs, read_split

    if read_attrs(path).get('problem') != problem_name:
        raise DatasetError(f'{path}: not a dataset of {problem_name}')
    split = read_split(path, 'validation')
    first = np.flatnonzero(np.r_[True, split.trajectory[1:] != split.trajectory[:-1]])
    if len(first) < n:
        raise ValueError(f'{path}: {len(first)} validation trajectories, {n} initial states asked for')
    pick = np.sort(np.random.default_rng(seed).choice(len(first), size=n, replace=False))
    return split.state[first[pick]]


def _init(problem_name: str, model_dir: str, area_level: int = 0, arc_structures: bool = True,
          law: str = 'dnn', dnn_options: dict | None = None) -> None:
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.optimal.solve import IndirectSolver

    problem = get_problem(problem_name)
    network = load_policy(model_dir) if law == 'dnn' else None
    settings = LoopSettings(limits=problem.extended_limits(area_level))
    # a fresh policy per landing (the laws that keep a plan), started as the guidance node starts it: no extremal
    _worker.update(problem=problem, new_policy=lambda: make_policy(law=law, problem=problem, dnn=network,
                                                                   optimal=None,
                                                                   control_rate_hz=settings.control_rate_hz,
                                                                   **(dnn_options or {})),
                   solver=IndirectSolver(problem=problem, arc_structures=arc_structures),
                   settings=settings)


def evaluate_state(initial_state: np.ndarray, settings: LoopSettings | None = None,
                   recorded: tuple[np.ndarray, np.ndarray, np.ndarray, str] | None = None,
                   dispersion: tuple[DispersionSet, np.random.SeedSequence] | None = None) -> dict:
    """Fly the worker's policy from ``initial_state`` and evaluate it against the optimal solution; with
    ``recorded`` = (times, states, controls, end reason) of the same landing run elsewhere (through the nodes),
    evaluate that one too, against the same optimal solution (``record['recorded']``). With ``dispersion`` = (set,
    landing seed) the flight is dispersed and costed on its applied controls (``fly``)."""
    problem, policy, solver = _worker['problem'], _worker['new_policy'](), _worker['solver']
    dispersions, dispersion_seed = dispersion or (None, None)
    run = fly(problem=problem, policy=policy, initial_state=initial_state,
              settings=settings or _worker.get('settings'), dispersions=dispersions, dispersion_seed=dispersion_seed)
    optimal = solver.solve(initial_state=initial_state)
    accepted = solver.criteria.rejects(optimal) is None
    dense = solver.dense_trajectory(optimal) if accepted else None
    controls = run.controls if run.applied_controls is None else run.applied_controls
    evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=controls,
                                  optimal=optimal if accepted else None, optimal_dense=dense)
    record = evaluation.as_dict()
    record.update(initial_state=[float(v) for v in initial_state], end_reason=run.end_reason,
                  optimal_solved=bool(accepted), flight_time=float(run.times[-1]))
    if recorded is not None:
        times, states, controls, end_reason = recorded
        record['recorded'] = evaluate_landing(problem=problem, times=times, states=states, controls=controls,
                                              optimal=optimal if accepted else None,
                                              optimal_dense=dense).as_dict()
        record['recorded'].update(initial_state=record['initial_state'], optimal_solved=bool(accepted),
                                  flight_time=float(times[-1]), end_reason=end_reason)
    return record


def summarise(records: list[dict]) -> dict:
    """The trajectory table's row: success rate, mean distances, mean optimality error (fractions)."""
    n = len(records)
    successes = [r for r in records if r['success']]
    optimality = [r['optimality_error'] for r in successes if r['optimality_error'] is not None]

    def mean(key, rows):
        values = [r[key] for r in rows if r.get(key) is not None]
        return float(np.mean(values)) if values else None

    return {
        'n': n,
        'success_rate': len(successes) / n if n else None,
        'soft_touchdown_rate': sum(1 for r in records if r['soft_touchdown']) / n if n else None,
        'optimality_error': float(np.mean(optimality)) if optimality else None,
        'optimality_error_median': float(np.median(optimality)) if optimality else None,
        'optimality_error_max': float(np.max(optimality)) if optimality else None,
        'optimal_unsolved': sum(1 for r in records if not r['optimal_solved']),
        'distance_r': mean('distance_r', records),
        'distance_v': mean('distance_v', records),
        'distance_theta_deg': mean('distance_theta_deg', records),
        'distance_omega_deg_s': mean('distance_omega_deg_s', records),
        'distance_r_successful': mean('distance_r', successes),
        'distance_v_successful': mean('distance_v', successes),
        'distance_theta_deg_successful': mean('distance_theta_deg', successes),
        'distance_omega_deg_s_successful': mean('distance_omega_deg_s', successes),
        'failures': [{'initial_state': r['initial_state'], 'end_reason': r['end_reason'],
                      'distance_tolerance_units': r['distance_tolerance_units']}
                     for r in records if not r['success']],
    }


def evaluate_policy(*, problem: str, model_dir: str | Path, n: int, seed: int, workers: int | None = None,
                    progress: bool = True, area_level: int = 0, states_from: str | Path | None = None,
                    arc_structures: bool = True, kept: dict[int, dict] | None = None,
                    on_record: Callable[[int, dict], None] | None = None,
                    dnn_options: dict | None = None) -> tuple[dict, list[dict]]:
    """Evaluate the model on ``n`` landings from A (or from A_level less A_(level-1)), or with ``states_from``
    from the initial states of that dataset's validation walks (``walk_initial_states``); returns (summary,
    per-landing records). ``arc_structures`` False leaves the arc-structure shooting out of the optimal
    solves (``IndirectSolver``): faster where many of them fail (TVR-MOC from A), fewer of them solved.
    ``kept``, ``on_record``: landings already evaluated, and each landing as it finishes; ``dnn_options``: the dnn
    law's settings (``evaluate_states``)."""
    if states_from is not None and area_level:
        raise ValueError('initial states from a dataset or from an area, not both')
    if states_from is not None:
        states = walk_initial_states(path=states_from, problem_name=problem, n=n, seed=seed)
        where = {'area': 'walks', 'states_from': str(states_from)}
    else:
        states = draw_initial_states(problem_name=problem, n=n, seed=seed, area_level=area_level)
        where = {'area': f'A{area_level}' if area_level else 'A'}
    records = evaluate_states(problem=problem, model_dir=model_dir, states=states, workers=workers,
                              progress=progress, area_level=area_level, arc_structures=arc_structures, kept=kept,
                              on_record=on_record, dnn_options=dnn_options)
    summary = summarise(records)
    summary.update(problem=problem, model=str(model_dir), seed=seed, arc_structures=arc_structures, **where)
    if dnn_options:
        summary['dnn_options'] = dict(dnn_options)
    return summary, records


def evaluate_states(*, problem: str, model_dir: str | Path, states: np.ndarray, workers: int | None = None,
                    progress: bool = True, area_level: int = 0,
                    recorded: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]] | None = None,
                    arc_structures: bool = True, dispersions: DispersionSet | None = None,
                    dispersion_seed: int = 0, law: str = 'dnn', kept: dict[int, dict] | None = None,
                    on_record: Callable[[int, dict], None] | None = None,
                    dnn_options: dict | None = None) -> list[dict]:
    """``evaluate_state`` of every initial state in worker processes; the records in the order of ``states``
    (``recorded``: one per state; ``arc_structures``: as in ``evaluate_policy``; ``dispersions``: landing i under
    that set with the errors of ``landing_seed(dispersion_seed, i)``; ``law``: the guidance law flown,
    ``lander_guidance.baselines.laws``, ``model_dir`` read for 'dnn' only). ``kept``: records of landings already
    evaluated, by index, not flown again; ``on_record(i, record)`` in this process as each landing finishes (in
    any order), so that a caller can keep it. ``dnn_options``: the dnn law's settings, as ``make_policy`` takes them
    (``thrust_margin``, ``compensated_delay_s``, ``navigation_filter``, ``terminal_radius_tu``)."""
    from tqdm import tqdm

    from lander_guidance.baselines.laws import check_law
    from lander_guidance.parallel import LocalBackend, run_tasks

    check_law(law, problem=problem)
    if law == 'dnn':
        load_policy(model_dir)  # fail early, in this process, on a bad model
    n = len(states)
    records: dict[int, dict] = {i: record for i, record in (kept or {}).items() if 0 <= i < n}
    todo = [i for i in range(n) if i not in records]
    if not todo:
        return [records[i] for i in range(n)]
    backend = LocalBackend(max(1, min(workers or os.cpu_count() or 1, len(todo))), initializer=_init,
                           initargs=(problem, str(model_dir), area_level, arc_structures, law, dnn_options))
    tasks = [(i, {'initial_state': states[i], 'recorded': recorded[i] if recorded else None,
                  'dispersion': None if dispersions is None else (dispersions, landing_seed(dispersion_seed, i))})
             for i in todo]
    failed = True
    with tqdm(total=n, initial=n - len(todo), desc=f'{problem} landings', unit='landing', file=sys.stderr,
              disable=not progress) as bar:
        def done(i: int, record: dict) -> None:
            records[i] = record
            if on_record is not None:
                on_record(i, record)
            bar.update()

        try:
            run_tasks(backend=backend, function=evaluate_state, tasks=tasks, done=done)
            failed = False
        finally:
            backend.close(failed=failed)
    return [records[i] for i in range(n)]
