"""The soak bench (bench/soak.py) for 30 s: simulator, guidance and recorder in realtime at 1 kHz; the recording
holds every tick and no process's memory grows (timing figures are printed by the bench, not asserted here).
The recorder splits its file every 10 s (``split_after_s``): the parts together hold every tick."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 30.0
RATE_HZ = 1000.0
SPLIT_AFTER_S = 10.0


def test_thirty_seconds_at_one_kilohertz_record_every_tick_with_flat_memory(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / 'bench' / 'soak.py'), '--duration-s', str(DURATION_S),
                             '--rate-hz', str(RATE_HZ), '--out', str(tmp_path), '--split-after-s', str(SPLIT_AFTER_S),
                             '--json'],
                            capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert result.stdout, result.stderr
    figures = json.loads(result.stdout.splitlines()[-1])
    assert result.returncode == 0, figures
    # the vehicle landed and then hovered on the target for the whole run: it ends on the time limit
    assert figures['episode_reason'] == 'time limit'
    assert figures['ticks_simulated'] == DURATION_S * RATE_HZ + 1
    assert figures['complete'] and figures['states_recorded'] == figures['ticks_simulated']
    # one part per 10 s of recording (the recorder starts before the first tick and may end a part early on a
    # loaded machine, so at least the three that 30 s of ticks need)
    assert figures['parts'] >= DURATION_S / SPLIT_AFTER_S, figures['parts']
    # the guidance timer answers the latest state: most states get a control of their own
    assert figures['states_answered'] > 0.5 * figures['ticks_simulated']
    latency = figures['latency_s']
    assert 0 < latency['p50'] <= latency['p99'] <= latency['max'] and math.isfinite(latency['max'])
    for name, memory in figures['memory'].items():
        assert len(memory['samples']) >= DURATION_S / 2, name  # sampled every second all along
        assert memory['rss_growth'] < 0.05, (name, memory['rss_growth'])  # flat after the warm-up
