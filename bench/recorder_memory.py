"""Where the recorder's memory goes over a long run: the MCAP writer alone, fed the soak's messages.

Writes ``--ticks`` ticks of a 1 kHz QUAD-QC run (one state and one control JointState per tick, encoded as the
simulator and the guidance node encode them, logged 1 ms apart) through ``McapRecorder``, with the recorder node's
``flush_period_s`` rule and chunk size applied on the log-time clock, and reports:

- the chunks written and how many a minute of the run writes;
- the Python heap (tracemalloc) kept after the warm-up (the first ``--warm-up-fraction`` of the ticks) and its growth
  per chunk written: what the writer keeps for the file's summary;
- the process's RSS (/proc/self/status) at the same two points.

    .venv/bin/python bench/recorder_memory.py --ticks 120000 --json

With ``--split-after-s S`` the writer is the node's ``SplitRecorder`` with ``split_after_s`` S (a new file every
S seconds of the run): its heap stays bounded by one part's chunk indexes.

Pure Python, no ROS: the figure isolates the writer from the rest of ``recorder_node``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from lander_guidance.nodes.recorder import CONTROL_TOPIC, STATE_TOPIC
from lander_guidance.nodes.recording_parts import SplitRecorder, recording_parts
from lander_guidance.nodes.recorder_node import CHUNK_BYTES, CHUNK_CAP_BYTES, FLUSH_PERIOD_S
from lander_sim.joint_state_cdr import JointStateLayout
from lander_sim.problems import get_problem
from lander_sim.sim_node import FRAME_ID

RATE_HZ = 1000.0


def rss_mib() -> float:
    """This process's resident set size [MiB]."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    raise RuntimeError('no VmRSS in /proc/self/status')


def measure(*, ticks: int, warm_up_fraction: float, flush_period_s: float, out: Path, split_after_s: float = 0.0
            ) -> dict:
    """Write ``ticks`` ticks to ``out``; the figures of the module docstring."""
    model = get_problem('quad-qc').model
    state = JointStateLayout(frame_id=FRAME_ID, name=model.state_names, field='position', n_values=model.n_state)
    control = JointStateLayout(frame_id=FRAME_ID, name=model.control_names, field='effort', n_values=model.n_control)
    recorder = SplitRecorder(out, chunk_size=CHUNK_CAP_BYTES if flush_period_s > 0 else CHUNK_BYTES,
                             split_after_ns=int(split_after_s * 1e9))
    recorder.register(STATE_TOPIC, 'sensor_msgs/msg/JointState')
    recorder.register(CONTROL_TOPIC, 'sensor_msgs/msg/JointState')
    period_ns, age_ns = int(1e9 / RATE_HZ), int(flush_period_s * 1e9)
    check_every = max(1, int(RATE_HZ * flush_period_s / 4))  # the node's timer: four checks a period
    warm_up = int(warm_up_fraction * ticks)
    tracemalloc.start()
    chunks, marks = 0, {}
    wall_start = time.perf_counter()
    for k in range(ticks):
        t_ns = 1_700_000_000 * 10**9 + k * period_ns
        sec, nanosec = divmod(k * period_ns, 10**9)
        part, position = len(recorder.parts), recorder.current._file.tell()  # noqa: SLF001 (counts the chunks)
        recorder.write(STATE_TOPIC, state.encode(sec, nanosec, [2.0, 10.0 - 1e-4 * k, 0.0, -0.1, 1e-5 * k]),
                       t_ns, t_ns)
        recorder.write(CONTROL_TOPIC, control.encode(sec, nanosec, [0.5, 1e-3 * (k % 7)]), t_ns + 200_000,
                       t_ns)
        if flush_period_s > 0 and k % check_every == 0:
            recorder.flush_older_than(age_ns=age_ns, now_ns=t_ns)
        chunks += len(recorder.parts) != part or recorder.current._file.tell() != position  # noqa: SLF001
        if k in (warm_up, ticks - 1):
            marks[k] = {'chunks': chunks, 'heap_bytes': tracemalloc.get_traced_memory()[0], 'rss_mib': rss_mib()}
    wall_s = time.perf_counter() - wall_start
    tracemalloc.stop()
    recorder.close()
    start, end = marks[warm_up], marks[ticks - 1]
    run_minutes = ticks / RATE_HZ / 60.0
    new_chunks = end['chunks'] - start['chunks']
    per_chunk = (end['heap_bytes'] - start['heap_bytes']) / max(1, new_chunks)
    minutes_after_warm_up = (ticks - 1 - warm_up) / RATE_HZ / 60.0
    return {
        'ticks': ticks, 'rate_hz': RATE_HZ, 'flush_period_s': flush_period_s, 'split_after_s': split_after_s,
        'parts': len(recorder.parts), 'chunks': chunks,
        'chunks_per_minute': chunks / run_minutes, 'heap_after_warm_up_mib': start['heap_bytes'] / 2**20,
        'heap_end_mib': end['heap_bytes'] / 2**20, 'heap_bytes_per_chunk': per_chunk,
        'heap_growth_mib_per_minute': (end['heap_bytes'] - start['heap_bytes']) / minutes_after_warm_up / 2**20,
        'rss_after_warm_up_mib': start['rss_mib'], 'rss_end_mib': end['rss_mib'],
        'file_mib': sum(p.stat().st_size for p in recording_parts(out)) / 2**20, 'wall_s': wall_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ticks', type=int, default=120_000, help='ticks of 1 ms (default: 2 minutes of the run)')
    parser.add_argument('--warm-up-fraction', type=float, default=0.2)
    parser.add_argument('--flush-period-s', type=float, default=FLUSH_PERIOD_S,
                        help=f'the recorder node\'s rule (default {FLUSH_PERIOD_S:g}; 0: full 32 KiB chunks only, '
                             'as before the rule)')
    parser.add_argument('--split-after-s', type=float, default=0.0,
                        help='a new file every this many seconds of the run (the node\'s split_after_s; 0: one file)')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    if args.ticks < 10 or not 0.0 <= args.warm_up_fraction < 0.9 or not args.split_after_s >= 0.0:
        parser.error('--ticks must be >= 10, --warm-up-fraction in [0, 0.9) and --split-after-s >= 0')
    with tempfile.TemporaryDirectory() as folder:
        result = measure(ticks=args.ticks, warm_up_fraction=args.warm_up_fraction,
                         flush_period_s=args.flush_period_s, out=Path(folder) / 'memory.mcap',
                         split_after_s=args.split_after_s)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for key, value in result.items():
            print(f'{key:>28}: {value:.4g}' if isinstance(value, float) else f'{key:>28}: {value}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
