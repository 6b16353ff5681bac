"""DNN-driven trajectories offline: exactly the stepping of the simulator node, without ROS.

At tick k the state x_k at t_k = k / rate is fed to the policy, its control is held for one control
period while RK4 steps of at most ``physics_dt`` propagate the dynamics, and the episode monitor
decides when the run ends (crash, target held, time limit).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from lander_sim.episode import EpisodeLimits, EpisodeMonitor
from lander_sim.integrator import Propagator
from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class LoopSettings:
    control_rate_hz: float = 100.0
    physics_dt_s: float = 0.001
    limits: EpisodeLimits | None = None  # None: the problem's own


@dataclass(kw_only=True)
class LoopRun:
    """A closed-loop run: ``times`` (K+1,) [s], ``states`` (K+1, n), ``controls`` (K, m) held on [t_k, t_k+1)."""

    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    end_reason: str


def fly(*, problem: Problem, policy: Callable[[np.ndarray], np.ndarray], initial_state: np.ndarray,
        settings: LoopSettings | None = None) -> LoopRun:
    """Fly ``policy`` from ``initial_state`` until the episode ends."""
    settings = settings or LoopSettings()
    model = problem.model
    period = 1.0 / settings.control_rate_hz
    propagate = Propagator(model=model, duration=period, physics_dt=settings.physics_dt_s)  # the simulator's own
    monitor = EpisodeMonitor(altitude_index=model.altitude_index, in_target=problem.in_success_region,
                             limits=settings.limits or problem.episode_limits)
    x = np.asarray(initial_state, dtype=float)
    times, states, controls = [0.0], [x], []
    k = 0
    if not monitor.update(0.0, x):
        while True:
            u = model.clip_control(np.asarray(policy(x), dtype=float))
            x = propagate(x, u)
            k += 1
            t = k * period
            controls.append(u)
            times.append(t)
            states.append(x)
            if monitor.update(t, x):
                break
    return LoopRun(times=np.array(times), states=np.array(states),
                   controls=np.array(controls).reshape(-1, model.n_control), end_reason=monitor.reason or '')
