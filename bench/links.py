"""Landing success over a lossy, late link: the guidance loop flown in realtime with ``link_node`` relays on
``/lander/state`` (simulator -> guidance) and ``/lander/control`` (guidance -> simulator), against drop
probability and delay.

For each problem and each (drop, delay) condition, ``--n`` landings from the initial states of ``lander evaluate``
(the same draw for the same ``--seed``) are flown as one campaign through the simulator (realtime, 100 Hz), the
guidance node (timer trigger) with the shipped model, both relays and the recorder (the episode messages only). A
landing succeeds when it enters the success region (the episode message's ``target_reached_at``). Both relays get
the same drop probability and delay (mean; jitter ``--jitter-fraction`` of it), each its own seed. Each QoS of
``--qos`` (``reliable:DEPTH`` or ``best-effort:DEPTH``) is that of the whole loop: the relays' and the nodes' own
on /lander/state and /lander/control (``qos_reliable``, ``qos_depth``). Over UDP
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``) unless ``--shared-memory``.

    .venv/bin/python bench/links.py [--problems quad-qc,ssc-moc] [--n 5] [--drops 0,0.2,0.5] \\
        [--delays-ms 0,20,50] [--jitter-fraction 0.25] [--qos reliable:1,best-effort:1] [--json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LINK = 'lander_guidance.nodes.link_node'


def fly_condition(*, problem: str, states: np.ndarray, drop: float, delay_s: float, jitter_s: float,
                  reliable: bool, depth: int, seed: int, out_dir: Path, shared_memory: bool) -> list[dict]:
    """The episode messages of the campaign of ``states`` over the relays of one condition."""
    from lander_guidance.nodes.run_record import read_run
    from lander_guidance.nodes.supervisor import node_command, node_env, reserve_domain_id, stop_process
    from lander_guidance.share import params_file

    recording = out_dir / 'links.mcap'
    recording.unlink(missing_ok=True)
    link = {'drop_probability': drop, 'delay_mean_s': delay_s, 'delay_jitter_s': jitter_s, 'reliable': reliable,
            'depth': depth}
    loop = {'qos_reliable': reliable, 'qos_depth': depth}
    nodes = [
        ('recorder_node', 'lander_guidance.nodes.recorder_node', {'output': str(recording),
                                                                   'topics': ['/lander/episode']}, None),
        ('link_state', LINK, {**link, 'input_topic': '/lander/state', 'output_topic': '/lander/state_link',
                              'seed': seed}, None),
        ('link_control', LINK, {**link, 'input_topic': '/lander/control_link', 'output_topic': '/lander/control',
                                'seed': seed + 1}, None),
        ('dnn_node', 'lander_guidance.nodes.dnn_node', {'trigger': 'timer', 'min_control_subscribers': 1, **loop},
         {'/lander/state': '/lander/state_link', '/lander/control': '/lander/control_link'}),
        ('sim_node', 'lander_sim.sim_node', {'clock_mode': 'realtime', 'initial_states': states.ravel().tolist(),
                                             'initial_state': states[0].tolist(), 'min_state_subscribers': 1,
                                             **loop}, None),
    ]
    with reserve_domain_id(None) as domain:
        env = node_env(domain)
        if not shared_memory:
            env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        processes = {}
        try:
            for name, module, parameters, remaps in nodes:
                with open(out_dir / f'{name}.log', 'wb') as log:
                    processes[name] = subprocess.Popen(
                        node_command(module, parameters, parameter_file=params_file(problem), remaps=remaps),
                        stdout=log, stderr=subprocess.STDOUT, env=env)
            if processes['sim_node'].wait(timeout=60 + 400 * len(states)) != 0:
                raise RuntimeError(f'sim_node failed: see {out_dir}/sim_node.log')
            for name in ('dnn_node', 'link_state', 'link_control', 'recorder_node'):
                stop_process(processes[name])
        finally:
            for process in processes.values():
                if process.poll() is None:
                    process.kill()
                    process.wait()
    return list(read_run(recording).episodes)


def parse_qos(text: str) -> tuple[bool, int]:
    """'reliable:10' -> (True, 10), 'best-effort:1' -> (False, 1); ValueError otherwise."""
    kind, _, depth = text.strip().partition(':')
    if kind not in ('reliable', 'best-effort') or not depth.isdigit() or int(depth) < 1:
        raise ValueError(f'--qos takes reliable:DEPTH or best-effort:DEPTH (DEPTH >= 1), not {text!r}')
    return kind == 'reliable', int(depth)


def main(argv: list[str] | None = None) -> int:
    from lander_guidance.evaluation.offline import draw_initial_states

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--problems', default='quad-qc,ssc-moc')
    parser.add_argument('--n', type=int, default=5, help='landings per problem and condition')
    parser.add_argument('--seed', type=int, default=0, help='seed of the initial states and of the links')
    parser.add_argument('--drops', default='0,0.2,0.5', help='drop probabilities (comma-separated)')
    parser.add_argument('--delays-ms', default='0,20,50', help='mean delays [ms] (comma-separated)')
    parser.add_argument('--jitter-fraction', type=float, default=0.25, help='delay jitter as a share of its mean')
    parser.add_argument('--qos', default='reliable:1000',
                        help='QoS of the loop, comma-separated reliable:DEPTH or best-effort:DEPTH (default '
                             'reliable:1000, the nodes\' own)')
    parser.add_argument('--shared-memory', action='store_true', help='Fast DDS default transports, not UDPv4')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    try:
        profiles = [parse_qos(text) for text in args.qos.split(',') if text.strip()]
    except ValueError as error:
        parser.error(str(error))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for problem in [p.strip() for p in args.problems.split(',') if p.strip()]:
            states = draw_initial_states(problem_name=problem, n=args.n, seed=args.seed)
            conditions = [(reliable, depth, float(drop), float(delay_ms)) for reliable, depth in profiles
                          for drop in args.drops.split(',') for delay_ms in args.delays_ms.split(',')]
            for reliable, depth, drop, delay_ms in conditions:
                start = time.monotonic()
                episodes = fly_condition(problem=problem, states=np.asarray(states), drop=drop,
                                         delay_s=delay_ms / 1e3, jitter_s=args.jitter_fraction * delay_ms / 1e3,
                                         reliable=reliable, depth=depth, seed=args.seed, out_dir=Path(tmp),
                                         shared_memory=args.shared_memory)
                successes = sum(e.get('target_reached_at') is not None for e in episodes)
                qos = f'{"reliable" if reliable else "best-effort"}:{depth}'
                row = {'problem': problem, 'qos': qos, 'drop': drop, 'delay_ms': delay_ms,
                       'landings': len(episodes), 'successes': successes, 'reasons': [e['reason'] for e in episodes],
                       'wall_s': time.monotonic() - start}
                rows.append(row)
                print(f"{problem} {qos} drop {drop:g}, delay {delay_ms:g} ms: {successes}/{len(episodes)} "
                      f"landed ({', '.join(row['reasons'])}; {row['wall_s']:.0f} s)", flush=True,
                      file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == '__main__':
    from lander_guidance.nodes.supervisor import interrupt_on_sigterm

    with interrupt_on_sigterm():  # a SIGTERM stops the nodes it started, as Ctrl-C does
        sys.exit(main())
