"""Soak: the simulator, the guidance node and the recorder in realtime at 1 kHz for a long run (default 10 min).

The three nodes run as ``lander run`` starts them (QUAD-QC's parameter file, the shipped model), with the
simulator in realtime at ``--rate-hz`` for ``--duration-s`` of simulated time (the vehicle lands, then hovers on
the target: ``after_target_s`` is the whole run) and the guidance node's timer at the same rate. Measured:

- missed deadlines: ticks published more than one period after the one before (a late tick; the wall timer
  does not catch up), and how far simulated time fell behind wall time over the run;
- tick-to-control latency: for each state, from its reception by the recorder to the reception of the first
  control that answers it (both on the recorder's clock): p50, p99, max;
- the resident memory (RSS, /proc/<pid>/status) of each process, sampled every ``--sample-s``: its growth from
  the end of the warm-up (the first ``--warm-up-fraction`` of the run) to the end, which must stay under 5 %;
- the recording's completeness: the states recorded against the ticks simulated (the episode message's count).

    .venv/bin/python bench/soak.py [--duration-s 600] [--rate-hz 1000] [--out runs/soak] [--json]

Exit status 0 when the recording is complete and every process's RSS growth is under 5 %, 1 otherwise.
(test/test_soak.py runs it for 30 s.)
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RSS_GROWTH_LIMIT = 0.05  # flat: under 5 % growth after the warm-up
NODES = {
    'recorder_node': 'lander_guidance.nodes.recorder_node',
    'dnn_node': 'lander_guidance.nodes.dnn_node',
    'sim_node': 'lander_sim.sim_node',
}


def rss_bytes(pid: int) -> int | None:
    """Resident set size [bytes] of process ``pid`` (VmRSS), None once it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def rss_growth(times_s: np.ndarray, rss: np.ndarray, *, warm_up_s: float) -> float:
    """Relative growth of RSS from the first samples after the warm-up to the last ones (a tenth of the samples
    after it, at least one, at each end): 0.03 = 3 %."""
    after = rss[times_s >= warm_up_s]
    if after.size < 2:
        raise ValueError(f'fewer than two RSS samples after the warm-up of {warm_up_s:g} s')
    k = max(1, after.size // 10)
    start, end = float(np.mean(after[:k])), float(np.mean(after[-k:]))
    return end / start - 1.0


def missed_deadlines(log_times_ns: np.ndarray, *, rate_hz: float) -> int:
    """Ticks received more than one period after the tick before (one period late or more)."""
    return int(np.sum(np.diff(log_times_ns) > 2e9 / rate_hz))


def tick_to_control_latency_s(state_stamps: np.ndarray, state_log_ns: np.ndarray, control_stamps: np.ndarray,
                              control_log_ns: np.ndarray) -> np.ndarray:
    """For each state answered by a control: the reception time of the first control with its stamp minus the
    state's reception time [s]."""
    order = np.argsort(control_log_ns, kind='stable')
    stamps, first = np.unique(control_stamps[order], return_index=True)
    first_log = control_log_ns[order][first]
    index = np.searchsorted(stamps, state_stamps)
    index = np.minimum(index, len(stamps) - 1)
    answered = stamps[index] == state_stamps
    return (first_log[index[answered]] - state_log_ns[answered]) / 1e9


def read_recording(path: Path) -> dict:
    """Stamps and reception times [ns] of the states and controls of a recording, and its episode messages."""
    from mcap.reader import make_reader

    from lander_guidance.nodes.recorder import stamp_ns_from_cdr

    from lander_guidance.nodes.recording_parts import recording_parts

    columns = {'/lander/state': ([], []), '/lander/control': ([], [])}
    episodes = []
    for part in recording_parts(path):
        with open(part, 'rb') as stream:
            messages = list(make_reader(stream).iter_messages())
        for _, channel, message in messages:
            if channel.topic in columns:
                stamps, logs = columns[channel.topic]
                stamps.append(stamp_ns_from_cdr(message.data))
                logs.append(message.log_time)
            elif channel.topic == '/lander/episode':
                from rclpy.serialization import deserialize_message
                from std_msgs.msg import String
                episodes.append(json.loads(deserialize_message(message.data, String).data))
    arrays = {topic: (np.array(s, dtype=np.int64), np.array(t, dtype=np.int64)) for topic, (s, t) in columns.items()}
    return {'states': arrays['/lander/state'], 'controls': arrays['/lander/control'], 'episodes': episodes}


def run_soak(*, duration_s: float, rate_hz: float, out_dir: Path, sample_s: float = 1.0,
             warm_up_fraction: float = 0.2, split_after_s: float = 0.0) -> dict:
    """Fly the soak run and measure it (see the module docstring); the figures as a dict."""
    from lander_guidance.nodes.recording_parts import recording_parts
    from lander_guidance.nodes.supervisor import node_command, node_env, reserve_domain_id, stop_process
    from lander_guidance.share import params_file

    out_dir.mkdir(parents=True, exist_ok=True)
    recording = out_dir / 'soak.mcap'
    recording.unlink(missing_ok=True)
    parameters = {
        'recorder_node': {'output': str(recording.resolve()), 'split_after_s': float(split_after_s)},
        'dnn_node': {'trigger': 'timer', 'rate_hz': rate_hz},
        'sim_node': {'clock_mode': 'realtime', 'control_rate_hz': rate_hz, 'time_limit_s': duration_s,
                     'after_target_s': duration_s},
    }
    samples: dict[str, list[tuple[float, int]]] = {name: [] for name in NODES}
    with reserve_domain_id(None) as domain:
        env = node_env(domain)
        processes = {}
        try:
            for name, module in NODES.items():
                with open(out_dir / f'{name}.log', 'wb') as log:
                    processes[name] = subprocess.Popen(
                        node_command(module, parameters[name], parameter_file=params_file('quad-qc')),
                        stdout=log, stderr=subprocess.STDOUT, env=env)
            start = time.monotonic()
            deadline = start + duration_s * 1.5 + 120.0
            while processes['sim_node'].poll() is None:
                now = time.monotonic()
                for name, process in processes.items():
                    rss = rss_bytes(process.pid)
                    if rss is not None:
                        samples[name].append((now - start, rss))
                if now > deadline:
                    raise RuntimeError(f'the soak run is not over after {deadline - start:.0f} s')
                for name in ('recorder_node', 'dnn_node'):
                    if processes[name].poll() is not None:
                        raise RuntimeError(f'{name} died (status {processes[name].returncode}): see {out_dir}')
                time.sleep(sample_s)
            wall_s = time.monotonic() - start
            if processes['sim_node'].returncode != 0:
                raise RuntimeError(f'sim_node exited with status {processes["sim_node"].returncode}')
            stop_process(processes['dnn_node'])
            if stop_process(processes['recorder_node']) != 0:
                raise RuntimeError('recorder_node did not close its file cleanly')
        finally:
            for process in processes.values():
                if process.poll() is None:
                    process.kill()
                    process.wait()
    record = read_recording(recording)
    (state_stamps, state_log), (control_stamps, control_log) = record['states'], record['controls']
    episode = record['episodes'][-1]
    unique_states = np.unique(state_stamps).size  # a re-sent tick 0 counts once
    latency = tick_to_control_latency_s(state_stamps, state_log, control_stamps, control_log)
    memory = {}
    for name, points in samples.items():
        times, rss = np.array([t for t, _ in points]), np.array([r for _, r in points], dtype=float)
        # warm-up: from the first tick (the samples before the episode's wall start) plus a fraction of the run
        warm_up_s = (wall_s - episode['wall_s']) + warm_up_fraction * episode['wall_s']
        memory[name] = {'rss_start_mib': float(rss[times >= warm_up_s][0] / 2**20),
                        'rss_end_mib': float(rss[-1] / 2**20),
                        'rss_growth': rss_growth(times, rss, warm_up_s=warm_up_s),
                        'samples': [[round(float(t), 1), int(r)] for t, r in zip(times, rss)]}
    return {
        'duration_s': duration_s, 'rate_hz': rate_hz, 'episode_reason': episode['reason'],
        'ticks_simulated': episode['ticks'] + 1, 'states_recorded': int(unique_states),
        'controls_recorded': int(control_stamps.size), 'states_answered': int(latency.size),
        'complete': unique_states == episode['ticks'] + 1,
        'missed_deadlines': missed_deadlines(state_log[np.unique(state_stamps, return_index=True)[1]],
                                             rate_hz=rate_hz),
        'behind_wall_s': float(episode['wall_s'] - episode['t']),
        'latency_s': {'p50': float(np.percentile(latency, 50)), 'p99': float(np.percentile(latency, 99)),
                      'max': float(latency.max())},
        'longest_hold_s': episode['longest_hold_s'],
        'memory': memory,
        'flat': all(m['rss_growth'] < RSS_GROWTH_LIMIT for m in memory.values()),
        'recording': str(recording),
        'parts': len(recording_parts(recording)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration-s', type=float, default=600.0, help='simulated (= wall) time of the run [s]')
    parser.add_argument('--rate-hz', type=float, default=1000.0, help='control rate of simulator and guidance [Hz]')
    parser.add_argument('--out', default='runs/soak', help='folder for the recording and the logs')
    parser.add_argument('--sample-s', type=float, default=1.0, help='RSS sampling period [s]')
    parser.add_argument('--warm-up-fraction', type=float, default=0.2, help='share of the run that is warm-up')
    parser.add_argument('--split-after-s', type=float, default=0.0,
                        help="the recorder's split_after_s: a new file every this many seconds [s] (0: one file)")
    parser.add_argument('--json', action='store_true', help='print the figures as JSON (RSS samples included)')
    args = parser.parse_args(argv)
    result = run_soak(duration_s=args.duration_s, rate_hz=args.rate_hz, out_dir=Path(args.out),
                      sample_s=args.sample_s, warm_up_fraction=args.warm_up_fraction,
                      split_after_s=args.split_after_s)
    if args.json:
        print(json.dumps(result))
    else:
        lat = result['latency_s']
        print(f"{result['duration_s']:g} s at {result['rate_hz']:g} Hz ({result['episode_reason']}): "
              f"{result['states_recorded']} of {result['ticks_simulated']} ticks recorded, "
              f"{result['missed_deadlines']} missed deadlines, {result['behind_wall_s']:.2f} s behind wall time, "
              f"{result['parts']} file(s)")
        print(f"tick-to-control latency: p50 {1e3 * lat['p50']:.3f} ms, p99 {1e3 * lat['p99']:.3f} ms, "
              f"max {1e3 * lat['max']:.3f} ms ({result['states_answered']} states answered)")
        for name, m in result['memory'].items():
            print(f"{name}: RSS {m['rss_start_mib']:.1f} -> {m['rss_end_mib']:.1f} MiB after the warm-up "
                  f"({100 * m['rss_growth']:+.2f} %)")
    return 0 if result['complete'] and result['flat'] else 1


if __name__ == '__main__':
    from lander_guidance.nodes.supervisor import interrupt_on_sigterm

    with interrupt_on_sigterm():  # a SIGTERM stops the nodes it started, as Ctrl-C does
        sys.exit(main())
