"""Fixed-step integration of a landing model under a zero-order-hold control."""
from __future__ import annotations

import numpy as np

from lander_sim.models import LandingModel


def rk4_step(model: LandingModel, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of length ``dt`` [s] with the control ``u`` held constant."""
    f = model.state_derivative
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def hold_and_propagate(*, model: LandingModel, x: np.ndarray, u: np.ndarray,
                       duration: float, physics_dt: float) -> np.ndarray:
    """Propagate ``x`` for ``duration`` [s] under ``u`` held constant, in steps of at most ``physics_dt`` [s]."""
    if duration < 0.0 or physics_dt <= 0.0:
        raise ValueError(f'need duration >= 0 and physics_dt > 0, got {duration}, {physics_dt}')
    steps = max(1, int(np.ceil(duration / physics_dt - 1e-9)))
    dt = duration / steps
    u = model.clip_control(np.asarray(u, dtype=float))
    x = np.asarray(x, dtype=float)
    for _ in range(steps):
        x = rk4_step(model, x, u, dt)
    return x
