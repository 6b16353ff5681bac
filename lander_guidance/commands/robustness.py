"""``lander robustness``: every guidance law from the same initial states, nominal and under dispersions.

Each law (the DNN, ZEM/ZEV, MPC and, for SSC-MOC, the convex guidance) flies the N initial states of ``lander
evaluate`` (the same draw for the same ``--seed``) at the dispersion levels ×0, ×0.5, ×1 and ×2 of the set
(``--dispersions``: 'default', 'none' or a YAML file, ``lander_sim.dispersions``). Printed: a table per level; written
to ``--out``: robustness.json (``{"problem", "dispersions", "laws": {law: {"success_rate", "optimality_error",
"step_time_us", ...}}}``, the figures at ×1 and ``by_level``), the per-flight records and robustness.png (success
and cost excess against the level).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lander_guidance.commands.common import fallback_options, positive_int
from lander_guidance.files import write_json
from lander_sim.problems import PROBLEMS


def add_dispersions_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--dispersions', default='none', metavar='default|none|FILE',
                        help="dispersion set: the problem's documented default, none, or a YAML file "
                             '(docs/robustness.md)')


def add_dnn_options(parser: argparse.ArgumentParser, *, per_level: bool) -> None:
    """The DNN law's options: --thrust-margin, --margin-rule, --compensate-delay, --filter-navigation,
    --terminal-radius, --terminal-reach, --estimate-thrust (``per_level``: the known delay is each dispersion
    level's, else the set's as given)."""
    from lander_guidance.commands.common import add_fallback_option, add_terminal_option
    from lander_guidance.learning.final_burn import MARGIN_RULES

    parser.add_argument('--thrust-margin', type=float, default=0.0, metavar='FRACTION',
                        help='the DNN flown with this fraction of the thrust in reserve for its final burn (landers; '
                             '0: off; docs/robustness.md)')
    parser.add_argument('--margin-rule', choices=MARGIN_RULES, default='stateless',
                        help="how the thrust margin is flown: 'stateless' (on the stopping curve of the weaker "
                             "engine, state by state) or 'final-burn' (latched over the final burn, spent at its end; "
                             'docs/robustness.md)')
    delay = "each level's" if per_level else "the --dispersions set's"
    flown = 'the DNN' if per_level else 'the law flown'
    parser.add_argument('--compensate-delay', action='store_true',
                        help=f'{flown} asked at its state predicted over {delay} state latency plus control delay '
                             '(known to the guidance; whole control periods)')
    parser.add_argument('--filter-navigation', action='store_true',
                        help='the DNN asked at its navigation state filtered by a Kalman filter on the nominal model, '
                             "designed for the --dispersions set as given (its navigation σ, its model errors as "
                             'process noise)' + (' at every level' if per_level else '') + ' (docs/robustness.md)')
    add_terminal_option(parser)
    add_fallback_option(parser)
    parser.add_argument('--flight-options', action='store_true',
                        help="the DNN flown with the problem's corrections measured for its default dispersion set "
                             '(lander_guidance.learning.flight_options: e.g. QUAD-TOC the delay compensation, the '
                             'thrust estimate, the terminal regulator and the navigation filter); instead of the '
                             'options one by one')
    parser.add_argument('--estimate-thrust', action='store_true',
                        help='the thrust acceleration estimated in flight from the states shown and the commands '
                             'given (its prior and noise the --dispersions set as given'
                             + (', at every level' if per_level else '') + ', paired over '
                             + ("each level's" if per_level else "the set's") + ' latency plus delay), the DNN '
                             "corrected for it: the QUAD's thrust divided by the estimate and, time-optimal, asked "
                             "at the state whose braking matches it; a lander's chain shown the mass whose nominal "
                             'engine is the estimated one (docs/robustness.md)')


# the DNN law's options: FlightOptions field -> (argparse destination, flag, the parser's default)
_DNN_OPTIONS = {'compensate_delay': ('compensate_delay', '--compensate-delay', False),
                'filter_navigation': ('filter_navigation', '--filter-navigation', False),
                'estimate_thrust': ('estimate_thrust', '--estimate-thrust', False),
                'terminal_radius_tu': ('terminal_radius', '--terminal-radius', 0.0),
                'terminal_reach_s': ('terminal_reach', '--terminal-reach', 0.0),
                'terminal_reach_pace_s': ('terminal_reach_pace', '--terminal-reach-pace', 0.0),
                'thrust_margin': ('thrust_margin', '--thrust-margin', 0.0),
                'margin_rule': ('margin_rule', '--margin-rule', 'stateless'),
                'fallback_model': ('fallback_model', '--fallback-model', ''),
                'fallback_radius_tu': ('fallback_radius', '--fallback-radius', 0.0),
                'fallback_window_s': ('fallback_window', '--fallback-window', 0.0)}


def apply_flight_options(*, args: argparse.Namespace, problem: str) -> None:
    """With ``--flight-options``, ``args`` gets the problem's flight options (``learning.flight_options``);
    ValueError where one of the DNN's options is also given by hand."""
    if not getattr(args, 'flight_options', False):
        return
    from lander_guidance.learning.flight_options import flight_options

    by_hand = [flag for dest, flag, default in _DNN_OPTIONS.values() if getattr(args, dest) != default]
    if by_hand:
        raise ValueError(f'--flight-options sets the DNN\'s options itself: give it alone, or {", ".join(by_hand)} '
                         'and the others one by one')
    for name, value in flight_options(problem).given().items():
        setattr(args, _DNN_OPTIONS[name][0], value)


def check_dnn_options(*, args: argparse.Namespace, problem, dispersions, levels: tuple[float, ...],
                      flown_instead: str | None, delay_for_any_law: bool = False) -> None:
    """ValueError for a bad DNN law option of ``args`` (``add_dnn_options``): a margin the model cannot fly, a margin
    rule without a margin, a latency plus delay that is not whole control periods at one of the dispersion
    ``levels`` (compensated or paired by the thrust estimate), a set the navigation filter or the thrust estimate
    cannot be designed for; or any of them given where the DNN does not fly (``flown_instead``: what flies instead,
    e.g. 'zem-zev'; None where the DNN flies), the delay compensation excepted with ``delay_for_any_law`` (a baseline is compensated as the DNN is). ``--flight-options`` is applied
    to ``args`` first (``apply_flight_options``)."""
    from lander_guidance.evaluation.closed_loop import LoopSettings
    from lander_guidance.learning.filtering import check_filter_set
    from lander_guidance.learning.final_burn import idle_rule_note
    from lander_guidance.learning.margin import check_thrust_margin
    from lander_guidance.learning.prediction import delay_periods
    from lander_guidance.learning.thrust_estimate import check_estimator_set

    if getattr(args, 'flight_options', False) and flown_instead is not None:
        raise ValueError(f'--flight-options is a setting of the dnn law, not of {flown_instead}')
    apply_flight_options(args=args, problem=problem.name)
    given = [flag for dest, flag, default in _DNN_OPTIONS.values()
             if getattr(args, dest) != default and not (dest == 'compensate_delay' and delay_for_any_law)]
    if given and flown_instead is not None:
        setting = 'is a setting' if len(given) == 1 else 'are settings'
        raise ValueError(f'{", ".join(given)} {setting} of the dnn law, not of {flown_instead}')
    check_thrust_margin(model=problem.model, margin=args.thrust_margin)
    if args.terminal_reach and not args.terminal_radius:
        raise ValueError('--terminal-reach needs a --terminal-radius')
    if args.terminal_reach_pace and not args.terminal_reach:
        raise ValueError('--terminal-reach-pace needs a --terminal-reach')
    new = [flag for flag, dest in (('--terminal-decay', 'terminal_decay'), ('--terminal-stall', 'terminal_stall'),
                                   ('--terminal-stall-radius', 'terminal_stall_radius')) if getattr(args, dest, 0.0)]
    if new:
        raise ValueError(f'{", ".join(new)}: flown by lander evaluate, not yet under dispersions')
    if fallback_options(args):
        from lander_guidance.learning.domain_guard import check_fallback

        check_fallback(problem=problem, model=args.fallback_model, primary_dir=getattr(args, 'model', None))
    if idle_rule_note(thrust_margin=args.thrust_margin, rule=args.margin_rule) is not None:
        raise ValueError(f'--margin-rule {args.margin_rule} needs a --thrust-margin > 0')
    if args.compensate_delay or getattr(args, 'compensate_baselines', False):
        for level in levels:
            scaled = dispersions.scaled(level)
            delay_periods(delay_s=scaled.state_latency_s + scaled.control_delay_s,
                          control_rate_hz=LoopSettings().control_rate_hz)
    if args.filter_navigation:
        check_filter_set(model=problem.model, dispersions=dispersions)
    if args.estimate_thrust:
        check_estimator_set(model=problem.model, dispersions=dispersions)
        for level in levels:
            scaled = dispersions.scaled(level)
            delay_periods(delay_s=scaled.state_latency_s + scaled.control_delay_s,
                          control_rate_hz=LoopSettings().control_rate_hz)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('robustness', help='guidance laws side by side, nominal and under dispersions')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--n', type=positive_int, default=20, help='initial states')
    parser.add_argument('--seed', type=int, default=0, help="seed of the initial states (lander evaluate's) and of "
                                                            'the dispersions (landing i: landing_seed(seed, i))')
    add_dispersions_option(parser)
    parser.add_argument('--laws', default='dnn,zem-zev,mpc', help='comma-separated: dnn, zem-zev, mpc, convex')
    parser.add_argument('--model', default=None, help='model directory of the DNN (default: the shipped model)')
    add_dnn_options(parser, per_level=True)
    parser.add_argument('--compensate-baselines', action='store_true',
                        help="ZEM/ZEV, MPC and the convex guidance asked at their state predicted over each level's "
                             'state latency plus control delay, the DNN\'s --compensate-delay prediction (known to '
                             'the guidance; whole control periods)')
    parser.add_argument('--dispersed-reference', action='store_true',
                        help="each flight's cost excess also over the optimum of its dispersed vehicle itself (the "
                             "draw's thrust, mass, steering and gravity; QUAD and SSC problems): "
                             'optimality_error_dispersed (docs/robustness.md)')
    parser.add_argument('--out', default='runs/robustness', help='folder for the JSON, the records and the PNG')
    parser.add_argument('--workers', type=positive_int, default=None,
                        help='local processes (default: all cores); not with --scheduler')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='fly on the Dask cluster of this scheduler instead of local processes')
    parser.add_argument('--json', action='store_true', help='print one JSON object instead of the table')
    parser.set_defaults(handler=run)


def percent(fraction: float | None) -> str:
    return '-' if fraction is None else f'{100 * fraction:.2f} %'


def format_table(summary: dict) -> str:
    """One row per law and level: success, mean cost excess, median step time, guidance compute per landing."""
    dispersed = any('optimality_error_dispersed' in row for figures in summary.values()
                    for row in figures['by_level'].values())
    lines = [f'{"law":>8} {"level":>6} {"success":>8} {"cost excess":>12}'
             + (f' {"over dispersed":>14}' if dispersed else '') + f' {"step [us]":>10} {"per landing [s]":>16}']
    for law, figures in summary.items():
        for level, row in figures['by_level'].items():
            excess = percent(row['optimality_error'])
            over = f' {percent(row.get("optimality_error_dispersed")):>14}' if dispersed else ''
            step = '-' if row['step_time_us'] is None else f'{row["step_time_us"]:.1f}'
            lines.append(f'{law:>8} {"x" + level:>6} {100 * row["success_rate"]:>7.1f}% {excess:>12}{over} {step:>10} '
                         f'{row["guidance_per_landing_s"]:>16.3f}')
    for law, figures in summary.items():  # a re-planning law's re-plans by the kind of plan they flew
        for level, row in figures['by_level'].items():
            if row.get('replans'):
                counts = ', '.join(f'{kind} {count}' for kind, count in row['replans'].items())
                lines.append(f'{law} x{level} re-plans: {counts}')
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.baselines.laws import parse_laws
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.evaluation.robustness import plot_levels, run_robustness, summarise
    from lander_guidance.learning.policy import PolicyLoadError, default_model_dir, load_policy
    from lander_sim.dispersions import DISPERSION_LEVELS, DispersionError, resolve_dispersions
    from lander_guidance.optimal.dispersed import check_dispersed_model
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    if args.workers is not None and args.scheduler is not None:
        print('lander robustness: --workers sets the local process pool; with --scheduler the cluster has its own',
              file=sys.stderr)
        return 2
    model_dir = Path(args.model) if args.model else default_model_dir(args.problem)
    try:
        laws = parse_laws(args.laws, problem=args.problem)
        dispersions = resolve_dispersions(args.dispersions, problem=problem)
        levels = (0.0,) if dispersions.is_zero else DISPERSION_LEVELS
        if 'dnn' in laws:
            load_policy(model_dir)
        check_dnn_options(args=args, problem=problem, dispersions=dispersions, levels=levels,
                          flown_instead=None if 'dnn' in laws else ','.join(laws))
        if args.dispersed_reference:
            check_dispersed_model(problem.model)
        if args.seed < 0:
            raise ValueError(f'--seed must be >= 0, got {args.seed}')
    except (DispersionError, PolicyLoadError, ValueError) as error:
        print(f'lander robustness: {error}', file=sys.stderr)
        return 2
    states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    try:
        records = run_robustness(problem=args.problem, model_dir=model_dir, states=states, seed=args.seed,
                                 dispersions=dispersions, laws=laws, workers=args.workers, scheduler=args.scheduler,
                                 progress=not args.json, thrust_margin=args.thrust_margin,
                                 thrust_margin_rule=args.margin_rule,
                                 compensate_delay=args.compensate_delay,
                                 compensate_baselines=args.compensate_baselines,
                                 filter_navigation=args.filter_navigation,
                                 estimate_thrust=args.estimate_thrust,
                                 dispersed_reference=args.dispersed_reference,
                                 terminal_radius_tu=args.terminal_radius, terminal_reach_s=args.terminal_reach,
                                 terminal_reach_pace_s=args.terminal_reach_pace,
                                 fallback=fallback_options(args) or None)
    except ValueError as error:  # an unreachable scheduler, a worker without the package
        print(f'lander robustness: {error}', file=sys.stderr)
        return 2
    summary = summarise(records=records, laws=laws, levels=levels)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {'problem': args.problem, 'dispersions': dispersions.as_dict(), 'n': args.n, 'seed': args.seed,
              'levels': list(levels), 'model': str(model_dir) if 'dnn' in laws else None,
              'thrust_margin': args.thrust_margin, 'thrust_margin_rule': args.margin_rule,
              'compensate_delay': args.compensate_delay,
              **({'compensate_baselines': True} if args.compensate_baselines else {}),
              **({'flight_options': True} if args.flight_options else {}),
              'filter_navigation': args.filter_navigation,
              **({'terminal_radius_tu': args.terminal_radius} if args.terminal_radius else {}),
              **({'terminal_reach_s': args.terminal_reach} if args.terminal_reach else {}),
              **({'terminal_reach_pace_s': args.terminal_reach_pace} if args.terminal_reach_pace else {}),
              **({'estimate_thrust': True} if args.estimate_thrust else {}),
              **fallback_options(args),
              **({'dispersed_reference': True} if args.dispersed_reference else {}),
              'laws': summary}
    write_json(out / 'robustness.json', result)
    with open(out / 'records.jsonl', 'w') as f:
        for record in records:
            f.write(json.dumps(record) + '\n')
    plot_levels(summary=summary, path=out / 'robustness.png',
                title=f'{args.problem}: {args.n} landings, dispersions {dispersions.name}, seed {args.seed}')
    if args.json:
        print(json.dumps(result))
    else:
        print(format_table(summary))
        print(f'written: {out / "robustness.json"}, {out / "records.jsonl"}, {out / "robustness.png"}')
    return 0
