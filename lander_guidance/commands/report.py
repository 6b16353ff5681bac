"""``lander report``: the paper's trajectory table (every problem asked for) and, with ``--generalisation``,
its generalisation table (QUAD-QC, SSC-MOC, RWSC-MOC from the extensions A1 and A2 of A), regenerated.

Each set of landings is evaluated once (``lander evaluate``'s evaluation) and its summary kept in
``OUT/trajectories/<problem>[_<area>].json`` (written, then renamed); until then each finished landing is kept
in ``OUT/trajectories/<problem>[_<area>].parts/`` (``files.RecordParts``). An interrupted report, even by
SIGKILL, resumes with the landings not yet done, and ``--force`` evaluates again. The tables are rewritten
from every summary in the folder (so runs for different problems, or with different ``--n``, add up; each row
gives its landing count):
``OUT/trajectory_table.md`` and ``OUT/generalisation_table.md``. ``--after-target``, ``--study`` and
``--figures`` add the after-target table and PNGs, the nonlinearity and depth tables (from the cells of
``lander study``) and the figures (``OUT/figures``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lander_guidance.commands.common import add_arc_structures_option, positive_int
from lander_guidance.files import RecordParts, write_json
from lander_sim.problems import AREA_LEVELS, PROBLEMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('report', help="regenerate the paper's trajectory table (Markdown)")
    parser.add_argument('--problems', default=','.join(PROBLEMS), help='comma-separated (default: all eight)')
    parser.add_argument('--models', default=None,
                        help='folder with one model directory per problem (<problem>_<objective>, e.g. '
                             'quad_qc); default: the shipped models')
    parser.add_argument('--n', type=positive_int, default=1000, help='landings per problem')
    parser.add_argument('--seed', type=int, default=0, help='seed of the initial states')
    parser.add_argument('--workers', type=positive_int, default=None)
    add_arc_structures_option(parser)
    parser.add_argument('--out', default='runs/report', help='folder for the summaries and the tables')
    parser.add_argument('--areas', default='A',
                        help="comma-separated initial areas to evaluate (A, A1, A2; default A): e.g. 'A1,A2' adds "
                             'landings from the extensions to an earlier run from A')
    parser.add_argument('--generalisation', action='store_true',
                        help="also the generalisation table: landings from A1 and A2 (problems of the paper's table "
                             'among --problems)')
    parser.add_argument('--after-target', type=float, default=None, metavar='S',
                        help="also the behaviour after the target: from each problem's default state, S seconds "
                             'after entering the success region (table and PNGs)')
    parser.add_argument('--figures', action='store_true',
                        help="also the figures (PNG, OUT/figures): each problem's DNN against the optimal control "
                             'from its default state, its optimal control profiles (with --data), and with '
                             '--generalisation DNN-driven trajectories from A1 and A2')
    parser.add_argument('--data', default='data/paper', help='folder of the datasets <problem>.h5 (for --figures)')
    parser.add_argument('--figure-flights', type=positive_int, default=20,
                        help='flights per area in the A1/A2 figures (default 20)')
    parser.add_argument('--study', default=None, metavar='DIR',
                        help="also the nonlinearity and depth tables, from the cells that 'lander study' kept in DIR")
    parser.add_argument('--force', action='store_true', help='evaluate again problems already summarised')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.evaluation.offline import evaluate_policy
    from lander_guidance.evaluation.report import GENERALISATION_PROBLEMS, generalisation_table, trajectory_table
    from lander_guidance.learning.policy import PolicyLoadError, default_model_dir
    from lander_sim.problems import get_problem

    names = [name.strip() for name in args.problems.split(',') if name.strip()]
    unknown = [name for name in names if name not in PROBLEMS]
    if unknown:
        print(f'lander report: unknown problems {unknown}; known: {", ".join(PROBLEMS)}', file=sys.stderr)
        return 2
    out = Path(args.out)
    (out / 'trajectories').mkdir(parents=True, exist_ok=True)
    areas = [area.strip() for area in args.areas.split(',') if area.strip()]
    if any(area not in AREA_LEVELS for area in areas):
        print(f'lander report: --areas takes {", ".join(AREA_LEVELS)}, not {args.areas!r}', file=sys.stderr)
        return 2
    jobs = [(name, area) for name in names for area in areas]
    if args.generalisation:
        jobs += [(name, area) for name in GENERALISATION_PROBLEMS if name in names for area in ('A1', 'A2')
                 if (name, area) not in jobs]
    summaries = {}
    for name, area in jobs:
        suffix = '' if area == 'A' else f'_{area}'
        path = out / 'trajectories' / f'{name}{suffix}.json'
        model_dir = (Path(args.models) / get_problem(name).slug) if args.models else default_model_dir(name)
        if path.exists() and not args.force:
            summary = json.loads(path.read_text())
            if summary.get('n') == args.n and summary.get('seed') == args.seed:
                summaries[name, area] = summary
                print(f'{name} {area}: kept {path}', file=sys.stderr)
                continue
        request = {'problem': name, 'area': area, 'model': str(model_dir), 'n': args.n, 'seed': args.seed,
                   'arc_structures': args.arc_structures}
        if args.force:
            RecordParts(folder=path.with_suffix('.parts'), request=request).remove()
        parts = RecordParts(folder=path.with_suffix('.parts'), request=request)
        kept = parts.kept()
        if parts.discarded or kept:
            print(f'{name} {area}: {len(kept)} landings kept in {parts.folder}'
                  + (f' ({parts.discarded} of another request removed)' if parts.discarded else ''), file=sys.stderr)
        try:
            summary, _ = evaluate_policy(problem=name, model_dir=model_dir, n=args.n, seed=args.seed,
                                         workers=args.workers, area_level=AREA_LEVELS[area],
                                         arc_structures=args.arc_structures, kept=kept, on_record=parts.keep)
        except PolicyLoadError as error:
            print(f'lander report: {name}: {error}', file=sys.stderr)
            return 2
        write_json(path, summary)
        parts.remove()
        summaries[name, area] = summary
    for path in sorted((out / 'trajectories').glob('*.json')):  # earlier runs' summaries into the same folder
        summary = json.loads(path.read_text())
        key = (summary.get('problem'), summary.get('area', 'A'))
        if key[0] in PROBLEMS and key not in summaries:
            summaries[key] = summary
    table = trajectory_table({name: summary for (name, area), summary in summaries.items() if area == 'A'})
    (out / 'trajectory_table.md').write_text(table)
    print(table)
    if args.generalisation or any(area != 'A' for _, area in summaries):
        table = generalisation_table({key: summary for key, summary in summaries.items() if key[1] != 'A'})
        (out / 'generalisation_table.md').write_text(table)
        print(table)
    if args.after_target is not None:
        table = _after_target(names=names, models=args.models, hold_s=args.after_target, out=out)
        (out / 'after_target_table.md').write_text(table)
        print(table)
    if args.study is not None:
        from lander_guidance.learning.study import budget_text, depth_table, load_cells, nonlinearity_table

        records = load_cells(args.study)
        if not records:
            print(f'lander report: no study cells in {args.study} (lander study --out {args.study})', file=sys.stderr)
            return 2
        for name, render in (('nonlinearity', nonlinearity_table), ('depth', depth_table)):
            table = render(records) + '\n' + budget_text(records)
            (out / f'{name}_table.md').write_text(table)
            print(table)
    if args.figures:
        _figures(names=names, models=args.models, data_dir=Path(args.data), out=out / 'figures',
                 areas=args.generalisation, flights=args.figure_flights, seed=args.seed)
    return 0


def _figures(*, names: list[str], models: str | None, data_dir: Path, out: Path, areas: bool, flights: int,
             seed: int) -> None:
    from lander_guidance.data.store import DatasetError, read_split
    from lander_guidance.evaluation.figures import (area_flights, control_profiles, dnn_against_optimal,
                                                    plot_area_flights, plot_control_profiles,
                                                    plot_dnn_against_optimal)
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.evaluation.report import GENERALISATION_PROBLEMS
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    for name in names:
        problem = get_problem(name)
        policy = load_policy((Path(models) / problem.slug) if models else default_model_dir(name))
        data = dnn_against_optimal(problem=problem, policy=policy, solver=IndirectSolver(problem=problem),
                                   initial_state=problem.default_initial_state)
        if data is None:
            print(f'{name}: no accepted optimal solution from the default state; no DNN-against-optimal figure',
                  file=sys.stderr)
        else:
            print(plot_dnn_against_optimal(path=out / f'{problem.slug}_dnn_vs_optimal.png', problem=problem,
                                           data=data), file=sys.stderr)
        dataset = data_dir / f'{problem.slug}.h5'
        try:
            split = read_split(dataset, 'validation')
        except DatasetError as error:
            print(f'{name}: no control profiles ({error})', file=sys.stderr)
        else:
            profiles = control_profiles(times=split.time, controls=split.control, trajectory=split.trajectory,
                                        count=5)
            print(plot_control_profiles(path=out / f'{problem.slug}_control_profiles.png', problem=problem,
                                        profiles=profiles), file=sys.stderr)
        if areas and name in GENERALISATION_PROBLEMS:
            states = {area: draw_initial_states(problem_name=name, n=flights, seed=seed, area_level=AREA_LEVELS[area])
                      for area in ('A1', 'A2')}
            print(plot_area_flights(path=out / f'{problem.slug}_areas.png', problem=problem,
                                    flights=area_flights(problem=problem, policy=policy, states_by_area=states)),
                  file=sys.stderr)


def _after_target(*, names: list[str], models: str | None, hold_s: float, out: Path) -> str:
    from dataclasses import asdict

    from lander_guidance.evaluation.after_target import fly_and_hold, measure_after_target, plot_after_target
    from lander_guidance.evaluation.report import after_target_table
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.problems import get_problem

    (out / 'after_target').mkdir(parents=True, exist_ok=True)
    figures = {}
    for name in names:
        problem = get_problem(name)
        policy = load_policy((Path(models) / problem.slug) if models else default_model_dir(name))
        run = fly_and_hold(problem=problem, policy=policy, initial_state=problem.default_initial_state, hold_s=hold_s)
        measured = measure_after_target(problem=problem, run=run)
        plot_after_target(path=out / 'after_target' / f'{problem.slug}.png', problem=problem, run=run,
                          figures=measured)
        write_json(out / 'after_target' / f'{problem.slug}.json', {'problem': name, **asdict(measured)})
    for name in PROBLEMS:  # this run's and earlier runs' problems, in the usual order
        path = out / 'after_target' / f'{get_problem(name).slug}.json'
        if path.exists():
            figures[name] = json.loads(path.read_text())
    return after_target_table(figures)
