"""``lander campaign``: N landings through the real nodes, evaluated from the recording, beside the offline ones.

The simulator (lockstep), the guidance node and the recorder start once, as separate processes over DDS, and
fly the N initial states of ``lander evaluate`` (the same draw for the same ``--seed``) one after another
(``sim_node``'s ``initial_states``): no process starts per landing. The MCAP is cut back into landings
(``split_landings``), each is evaluated against the optimal solution of its initial state, and the same
states are flown offline (``evaluation.closed_loop``) against the same optimal solutions. Printed: the
trajectory table's row for both, how many landings differ in success, the difference of the mean optimality
error, and the throughput (ticks per second inside the landings, landings per minute of the whole node run).

With ``--dispersions`` (as ``lander robustness``), landing i flies under the set with the errors of
``landing_seed(seed, i)`` both through the nodes and offline; the recording holds what the guidance was shown, so
each recorded landing is judged on its true states, replayed from its recorded controls
(``lander_sim.dispersions.replay_true_states``), whose end agrees with the episode message's true final state.
The DNN law's options (``--thrust-margin``, ``--margin-rule``, ``--compensate-delay``: the set's latency plus delay,
also for a baseline law, ``--filter-navigation``: the filter designed for the set) are ``dnn_node``'s parameters and
the offline flights' ``make_policy`` settings alike.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from lander_guidance.commands.common import add_arc_structures_option, fallback_options, positive_int
from lander_guidance.commands.robustness import add_dispersions_option, add_dnn_options, check_dnn_options
from lander_guidance.commands.run import add_law_option
from lander_guidance.files import write_json
from lander_sim.problems import PROBLEMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('campaign', help='N landings through the nodes over DDS, evaluated from the MCAP')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--n', type=positive_int, default=100, help='landings')
    parser.add_argument('--seed', type=int, default=0, help="seed of the initial states (lander evaluate's)")
    parser.add_argument('--model', default=None, help='model directory (default: the shipped model)')
    parser.add_argument('--out', default='runs/campaign', help='folder for the MCAP, the logs and the JSON')
    parser.add_argument('--workers', type=positive_int, default=None, help='processes of the evaluation')
    add_arc_structures_option(parser)
    add_dispersions_option(parser)
    add_law_option(parser)
    add_dnn_options(parser, per_level=False)
    parser.add_argument('--timeout', type=float, default=None, metavar='S',
                        help='wall-time limit of the node run [s] (default: 60 s + 10 s per landing)')
    parser.set_defaults(handler=run)


def compare(*, ros: list[dict], offline: list[dict]) -> dict:
    """Landing by landing: success disagreements and the mean optimality errors of the successful landings."""
    from lander_guidance.evaluation.offline import summarise

    disagreements = [i for i, (a, b) in enumerate(zip(ros, offline)) if a['success'] != b['success']]
    ros_summary, offline_summary = summarise(ros), summarise(offline)
    difference = None
    if ros_summary['optimality_error'] is not None and offline_summary['optimality_error'] is not None:
        difference = ros_summary['optimality_error'] - offline_summary['optimality_error']
    return {'ros': ros_summary, 'offline': offline_summary, 'success_disagreements': disagreements,
            'optimality_error_difference': difference}


def true_flight(*, problem, dispersions, seed, initial_state, recorded: tuple, episode: dict,
                tolerance: float = 1e-9) -> tuple:
    """A dispersed landing's recorded (times, shown states, commands, reason) as (times, true states, applied
    controls, reason), replayed from its commands; ValueError when the replay does not end at the episode's true
    final state (to ``tolerance``, relative)."""
    from lander_guidance.evaluation.closed_loop import LoopSettings
    from lander_sim.dispersions import replay_true_states

    times, _, commands, reason = recorded
    settings = LoopSettings()
    states, applied = replay_true_states(problem=problem, dispersions=dispersions, seed=seed,
                                         initial_state=initial_state, commands=commands,
                                         control_rate_hz=float(episode['control_rate_hz']),
                                         physics_dt_s=settings.physics_dt_s)
    final = np.asarray(episode['state'], dtype=float)
    if not np.allclose(states[-1], final, rtol=tolerance, atol=0.0):
        raise ValueError(f'landing {episode.get("episode")}: the replayed true flight ends at {states[-1].tolist()}, '
                         f'the simulator at {final.tolist()}')
    return times, states, applied, reason


def dnn_law_settings(*, args: argparse.Namespace, problem, dispersions, spec: str) -> tuple[dict, dict]:
    """The dnn law's options of ``args`` as (``make_policy`` settings, ``dnn_node`` parameters); ``spec`` the
    dispersion set as the simulator is given it. ValueError for a bad one, or one with another law
    (``check_dnn_options``)."""
    check_dnn_options(args=args, problem=problem, dispersions=dispersions, levels=(1.0,),
                      flown_instead=None if args.law == 'dnn' else args.law, delay_for_any_law=True)
    settings, parameters = {}, {}
    if args.thrust_margin:
        settings['thrust_margin'] = parameters['thrust_margin'] = float(args.thrust_margin)
    if args.margin_rule != 'stateless':
        settings['thrust_margin_rule'] = parameters['thrust_margin_rule'] = args.margin_rule
    if args.compensate_delay:
        delay = dispersions.state_latency_s + dispersions.control_delay_s
        settings['compensated_delay_s'] = parameters['compensated_delay_s'] = float(delay)
    if args.filter_navigation:
        settings['navigation_filter'], parameters['navigation_filter'] = dispersions, spec
    if args.terminal_radius:
        settings['terminal_radius_tu'] = parameters['terminal_radius_tu'] = float(args.terminal_radius)
    if args.terminal_reach:
        settings['terminal_reach_s'] = parameters['terminal_reach_s'] = float(args.terminal_reach)
    if args.terminal_reach_pace:
        settings['terminal_reach_pace_s'] = parameters['terminal_reach_pace_s'] = float(args.terminal_reach_pace)
    for key, value in fallback_options(args).items():  # the model by name or path, as dnn_node takes it
        settings[key] = parameters[key] = value
    if args.estimate_thrust:  # paired over the set's latency plus delay, as dnn_node pairs it
        settings['thrust_estimate'], parameters['thrust_estimate'] = dispersions, spec
        settings['thrust_estimate_delay_s'] = float(dispersions.state_latency_s + dispersions.control_delay_s)
    return settings, parameters


def run(args: argparse.Namespace) -> int:
    from lander_guidance.baselines.laws import check_law
    from lander_guidance.evaluation.offline import draw_initial_states, evaluate_states
    from lander_sim.dispersions import DEFAULT_DISPERSIONS, DispersionError, landing_seed, resolve_dispersions
    from lander_sim.problems import get_problem
    from lander_guidance.evaluation.recorded import controls_on_state_grid
    from lander_guidance.learning.policy import PolicyLoadError, default_model_dir, load_policy
    from lander_guidance.nodes.run_record import read_run, split_landings
    from lander_guidance.nodes.supervisor import run_landing

    model_dir = Path(args.model) if args.model else default_model_dir(args.problem)
    try:
        check_law(args.law, problem=args.problem)
        if args.law == 'dnn':
            load_policy(model_dir)
    except (PolicyLoadError, ValueError) as error:
        print(f'lander campaign: {error}', file=sys.stderr)
        return 2
    problem = get_problem(args.problem)
    try:
        dispersions = resolve_dispersions(args.dispersions, problem=problem)
        landing_seed(args.seed)
        spec = (args.dispersions if args.dispersions in (DEFAULT_DISPERSIONS, 'none')
                else str(Path(args.dispersions).resolve()))
        dnn_options, guidance_parameters = dnn_law_settings(args=args, problem=problem, dispersions=dispersions,
                                                            spec=spec)
    except (DispersionError, ValueError) as error:
        print(f'lander campaign: {error}', file=sys.stderr)
        return 2
    dispersed = not dispersions.is_zero
    states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    sim_parameters = {'initial_states': [float(v) for v in states.ravel()]}
    if dispersed:
        sim_parameters.update(dispersions=spec, dispersion_seed=args.seed)
    out = Path(args.out)
    started = time.monotonic()
    try:
        recording = run_landing(problem=args.problem, initial_state=states[0], out_dir=out, model_dir=model_dir,
                                clock_mode='lockstep', timeout_s=args.timeout or 60.0 + 10.0 * args.n,
                                sim_parameters=sim_parameters, law=args.law,
                                guidance_parameters=guidance_parameters)
    except RuntimeError as error:
        print(f'lander campaign: {error}', file=sys.stderr)
        return 1
    node_wall_s = time.monotonic() - started
    try:
        landings = split_landings(read_run(recording))
    except ValueError as error:
        print(f'lander campaign: the recording does not cut into landings: {error}', file=sys.stderr)
        return 1
    if len(landings) != args.n:
        print(f'lander campaign: {len(landings)} landings recorded, {args.n} flown', file=sys.stderr)
        return 1
    recorded = [(landing.state_times, landing.states,
                 controls_on_state_grid(state_times=landing.state_times, control_times=landing.control_times,
                                        controls=landing.controls), landing.episode.get('reason', ''))
                for landing in landings]
    if dispersed:
        try:
            recorded = [true_flight(problem=problem, dispersions=dispersions, seed=landing_seed(args.seed, i),
                                    initial_state=states[i], recorded=one, episode=landing.episode)
                        for i, (one, landing) in enumerate(zip(recorded, landings))]
        except ValueError as error:
            print(f'lander campaign: {error}', file=sys.stderr)
            return 1
    records = evaluate_states(problem=args.problem, model_dir=model_dir, states=states, workers=args.workers,
                              arc_structures=args.arc_structures, recorded=recorded,
                              dispersions=dispersions if dispersed else None, dispersion_seed=args.seed,
                              law=args.law, dnn_options=dnn_options)
    comparison = compare(ros=[r['recorded'] for r in records], offline=records)
    ticks = sum(int(landing.episode['ticks']) for landing in landings)
    landing_wall_s = sum(float(landing.episode['wall_s']) for landing in landings)
    throughput = {'ticks': ticks, 'ticks_per_s': ticks / landing_wall_s, 'tick_ms': 1e3 * landing_wall_s / ticks,
                  'landings_per_minute': 60.0 * args.n / node_wall_s, 'node_run_wall_s': node_wall_s}
    result = {'problem': args.problem, 'n': args.n, 'seed': args.seed, 'law': args.law,
              'dnn_options': dict(guidance_parameters),
              'model': str(model_dir) if args.law == 'dnn' else None,
              'dispersions': dispersions.as_dict(),
              'recording': str(recording), **comparison, 'throughput': throughput}
    write_json(out / 'campaign.json', result)
    _print(result)
    return 0


def _print(result: dict) -> None:
    def row(label: str, s: dict) -> str:
        optimality = '-' if s['optimality_error'] is None else f"{100 * s['optimality_error']:.3f} %"
        return (f"{label:>8}: success {100 * s['success_rate']:.1f} %, r {s['distance_r']:.4g} m, "
                f"v {s['distance_v']:.4g} m/s, θ {s['distance_theta_deg']:.4g} deg, optimality {optimality}")

    print(f"{result['problem']}: {result['n']} landings by {result['law']} through the nodes (seed {result['seed']}, dispersions "
          f"{result['dispersions']['name']})")
    print(row('ROS 2', result['ros']))
    print(row('offline', result['offline']))
    difference = result['optimality_error_difference']
    shown = '-' if difference is None else f'{100 * difference:+.4f} percentage points'
    t = result['throughput']
    print(f"  success disagreements: {len(result['success_disagreements'])}; optimality ROS 2 - offline: {shown}")
    print(f"  {t['ticks']} ticks, {t['ticks_per_s']:.0f} ticks/s ({t['tick_ms']:.3f} ms per tick); "
          f"{t['landings_per_minute']:.1f} landings/min over the whole node run ({t['node_run_wall_s']:.1f} s)")
    print(f"  written: {result['recording']} and campaign.json beside it")
