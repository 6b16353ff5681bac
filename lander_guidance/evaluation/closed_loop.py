"""DNN-driven trajectories offline: exactly the stepping of the simulator node, without ROS.

At tick k the state x_k at t_k = k / rate is fed to the policy, its control is held for one control
period while RK4 steps of at most ``physics_dt`` propagate the dynamics, and the episode monitor
decides when the run ends (crash, target held, time limit). With a dispersion set
(``lander_sim.dispersions``) the policy sees the dispersed observation, the actuators and the true dynamics
carry the landing's errors, and the monitor judges the true state, as in the simulator node with the same set
and seed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from lander_sim.dispersions import DispersedPlant, DispersionSet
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
    """A closed-loop run: ``times`` (K+1,) [s], ``states`` (K+1, n), ``controls`` (K, m) held on [t_k, t_k+1).

    With dispersions, ``states`` are the true states, ``controls`` the commands and ``applied_controls`` what the
    actuators did on [t_k, t_k+1) (delayed, with their errors) and ``observations`` (K, n) what the policy was shown
    at t_k; without, both are None.
    """

    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    end_reason: str
    applied_controls: np.ndarray | None = None
    observations: np.ndarray | None = None


def fly(*, problem: Problem, policy: Callable[[np.ndarray], np.ndarray], initial_state: np.ndarray,
        settings: LoopSettings | None = None, dispersions: DispersionSet | None = None,
        dispersion_seed: np.random.SeedSequence | None = None) -> LoopRun:
    """Fly ``policy`` from ``initial_state`` until the episode ends; with ``dispersions``, under that set and the
    errors drawn from ``dispersion_seed`` (``lander_sim.dispersions.landing_seed``, required with a set)."""
    settings = settings or LoopSettings()
    if dispersions is not None:
        return _fly_dispersed(problem=problem, policy=policy, initial_state=initial_state, settings=settings,
                              dispersions=dispersions, seed=dispersion_seed)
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


def _fly_dispersed(*, problem: Problem, policy: Callable[[np.ndarray], np.ndarray], initial_state: np.ndarray,
                   settings: LoopSettings, dispersions: DispersionSet,
                   seed: np.random.SeedSequence | None) -> LoopRun:
    """``fly`` through a ``DispersedPlant``: the policy sees its observation, the monitor its true state."""
    if seed is None:
        raise ValueError('a dispersed flight needs its dispersion_seed (lander_sim.dispersions.landing_seed)')
    model = problem.model
    period = 1.0 / settings.control_rate_hz
    plant = DispersedPlant(problem=problem, dispersions=dispersions, seed=seed, initial_state=initial_state,
                           control_rate_hz=settings.control_rate_hz, physics_dt_s=settings.physics_dt_s)
    monitor = EpisodeMonitor(altitude_index=model.altitude_index, in_target=problem.in_success_region,
                             limits=settings.limits or problem.episode_limits)
    x = plant.state
    times, states, controls, applied, observations = [0.0], [x], [], [], []
    k = 0
    if not monitor.update(0.0, x):
        while True:
            observations.append(plant.observation())
            u = model.clip_control(np.asarray(policy(observations[-1]), dtype=float))
            x = plant.advance(u)
            k += 1
            t = k * period
            controls.append(u)
            applied.append(plant.last_applied)
            times.append(t)
            states.append(x)
            if monitor.update(t, x):
                break
    return LoopRun(times=np.array(times), states=np.array(states),
                   controls=np.array(controls).reshape(-1, model.n_control), end_reason=monitor.reason or '',
                   applied_controls=np.array(applied).reshape(-1, model.n_control),
                   observations=np.array(observations).reshape(-1, model.n_state))
