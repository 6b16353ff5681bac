"""``lander run``: one landing through the simulator, guidance and recorder nodes, evaluated from the MCAP; the
guidance node flies the DNN or, with ``--law``, a baseline law (``lander_guidance.baselines.laws``)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lander_guidance.commands.common import parse_state
from lander_guidance.files import write_json
from lander_sim.problems import PROBLEMS, get_problem


def add_law_option(parser: argparse.ArgumentParser) -> None:
    """``--law``: the guidance node's law (shared by ``lander run`` and ``lander campaign``)."""
    from lander_guidance.baselines.laws import LAWS

    parser.add_argument('--law', choices=LAWS, default='dnn',
                        help="guidance law of the node (default dnn: the network of --model; convex: ssc-moc only)")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('run', help='run one DNN-guided landing through the ROS 2 nodes')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--x0', default=None, help='initial state, comma-separated, SI units '
                        '(default: the problem\'s fixed state in A, Problem.default_initial_state; quad: '
                        '3,12,0.5,-0.5,0.1)')
    parser.add_argument('--out', default='runs/latest', help='folder for the MCAP, the JSON and the PNG')
    parser.add_argument('--model', default=None, help='model directory (default: the shipped model)')
    parser.add_argument('--clock', choices=('lockstep', 'realtime'), default='lockstep')
    parser.add_argument('--timeout', type=float, default=180.0, help='wall-time limit of the run [s]')
    add_law_option(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.baselines.laws import check_law
    from lander_guidance.learning.policy import PolicyLoadError, default_model_dir, load_policy

    problem = get_problem(args.problem)
    try:
        x0 = (parse_state(args.x0, problem=problem, require_in_area=False) if args.x0
              else problem.default_initial_state)
        check_law(args.law, problem=problem.name)
        model_dir = Path(args.model) if args.model else default_model_dir(problem.name)
        if args.law == 'dnn':
            load_policy(model_dir)
    except (ValueError, PolicyLoadError) as error:
        print(f'lander run: {error}', file=sys.stderr)
        return 2
    result = run_and_evaluate(problem_name=problem.name, initial_state=x0, out_dir=Path(args.out),
                              model_dir=model_dir, clock_mode=args.clock, timeout_s=args.timeout, law=args.law)
    evaluation = result['evaluation']
    print(f"{problem.name} landing by {args.law} from x0 = {np.array2string(x0, precision=3)}: "
          f"{'SUCCESS' if evaluation['success'] else 'FAILURE'} ({result['end_reason']})")
    print(f"  closest approach at t = {evaluation['final_time']:.2f} s: |r| = {evaluation['distance_r']:.4f} m, "
          f"|v| = {evaluation['distance_v']:.4f} m/s, |θ| = {evaluation['distance_theta_deg']:.3f} deg")
    if evaluation['optimality_error'] is not None:
        print(f"  cost {evaluation['cost']:.3f} against optimal {evaluation['optimal_cost']:.3f}: "
              f"optimality error {100 * evaluation['optimality_error']:.3f} %")
    for key in ('recording', 'evaluation_file', 'plot'):
        print(f'  {key}: {result[key]}')
    return 0


def run_and_evaluate(*, problem_name: str, initial_state: np.ndarray, out_dir: Path, model_dir: Path,
                     clock_mode: str = 'lockstep', timeout_s: float = 180.0, domain_id: int | None = None,
                     law: str = 'dnn') -> dict:
    """Run the three nodes (the guidance node flying ``law``), evaluate the recording against the optimal
    solution, write JSON and PNG."""
    from lander_guidance.evaluation.plots import plot_landing
    from lander_guidance.evaluation.recorded import evaluate_recording
    from lander_guidance.nodes.run_record import read_run
    from lander_guidance.nodes.supervisor import run_landing
    from lander_guidance.optimal.solve import IndirectSolver

    problem = get_problem(problem_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    recording = run_landing(problem=problem.name, initial_state=initial_state, out_dir=out_dir,
                            model_dir=model_dir, clock_mode=clock_mode, timeout_s=timeout_s, domain_id=domain_id,
                            law=law)
    record = read_run(recording)
    solver = IndirectSolver(problem=problem)
    optimal = solver.solve(initial_state=initial_state)
    accepted = solver.criteria.rejects(optimal) is None
    dense = solver.dense_trajectory(optimal) if accepted else None
    evaluation = evaluate_recording(problem=problem, record=record, optimal=optimal if accepted else None,
                                    optimal_dense=dense).as_dict()
    end_reason = record.episode.get('reason', 'unknown')
    summary = {
        'problem': problem.name, 'initial_state': [float(v) for v in initial_state],
        'law': law, 'model': str(model_dir) if law == 'dnn' else None, 'clock_mode': clock_mode, 'end_reason': end_reason,
        'recording': str(recording), 'recovered_recording': bool(record.recovered),
        'optimal': optimal.summary(), 'evaluation': evaluation,
        'success': evaluation['success'], 'optimality_error': evaluation['optimality_error'],
    }
    evaluation_file = write_json(out_dir / 'evaluation.json', summary, indent=2)
    n = problem.model.n_state
    plot = plot_landing(
        path=out_dir / 'landing.png', problem_name=problem.name, state_names=problem.model.state_names,
        dnn_times=record.state_times, dnn_states=record.states, dnn_control_times=record.control_times,
        dnn_controls=record.controls,
        optimal_times=dense[0] if dense else None, optimal_states=dense[1][:, :n] if dense else None,
        optimal_controls=solver.dense_controls(optimal, dense) if dense else None,
        title=(f"{'success' if evaluation['success'] else 'failure'}; optimality error "
               + (f"{100 * evaluation['optimality_error']:.2f} %" if evaluation['optimality_error'] is not None
                  else 'n/a')))
    summary.update(evaluation_file=str(evaluation_file), plot=str(plot))
    return summary
