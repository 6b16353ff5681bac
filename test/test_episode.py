"""The episode rule (lander_sim.episode): the simulator node's tick times (k / rate) and the offline loop's
(k × period) end a run at the same tick, though they differ in the last bit."""
import numpy as np
import pytest

from lander_sim.episode import EpisodeLimits, EpisodeMonitor

RATE_HZ = 100.0


def _end_tick(time_of, *, enter_tick: int, limits: EpisodeLimits) -> tuple[int, str]:
    """The tick at which a run whose state enters the target at ``enter_tick`` (and stays) ends."""
    state = {'k': 0}
    monitor = EpisodeMonitor(altitude_index=0, in_target=lambda x: state['k'] >= enter_tick, limits=limits)
    for k in range(100_000):
        state['k'] = k
        if monitor.update(time_of(k), np.array([1.0])):
            return k, monitor.reason
    raise AssertionError('the run never ended')


@pytest.mark.parametrize('enter_tick', [252, 3, 1000, 1717])
def test_the_node_and_the_offline_tick_times_end_a_run_at_the_same_tick(enter_tick):
    """Tick 252 entering at 2.52 s is the case found through the nodes: 452 / 100 - 2.52 is 1.9999999999999996
    but 452 × 0.01 - 2.52 is 2.0000000000000004; both must hold the target 2 s, i.e. end at tick 452."""
    limits = EpisodeLimits(floor_altitude_m=-1.0, time_limit_s=30.0, after_target_s=2.0)
    node = _end_tick(lambda k: k / RATE_HZ, enter_tick=enter_tick, limits=limits)
    offline = _end_tick(lambda k: k * (1.0 / RATE_HZ), enter_tick=enter_tick, limits=limits)
    assert node == offline == (min(enter_tick + 200, 3000), 'target' if enter_tick + 200 <= 3000 else 'time limit')


def test_the_time_limit_ends_at_its_tick_either_way():
    limits = EpisodeLimits(floor_altitude_m=-1.0, time_limit_s=0.07, after_target_s=2.0)  # 7 × 0.01 is 0.07000000000000001
    for time_of in (lambda k: k / RATE_HZ, lambda k: k * (1.0 / RATE_HZ)):
        assert _end_tick(time_of, enter_tick=10**9, limits=limits) == (7, 'time limit')
