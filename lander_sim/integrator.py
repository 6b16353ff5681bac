"""Fixed-step integration of a landing model under a zero-order-hold control.

``hold_and_propagate`` runs classical RK4 on the model's dynamics in its own units, compiled by numba where it
is installed (one compilation per model and process, about a second), else in plain Python (``rk4_step``):
the same steps, slower. RK4 commutes with the linear change of units, so both give the SI result
of ``rk4_step`` to rounding.
"""
from __future__ import annotations

import numpy as np

from lander_sim.models import LandingModel

_COMPILED: dict[str, object] = {}


def compile_rk4(derivative):
    """numba function (x (n,), u, dt, steps, parameters) -> x after ``steps`` classical RK4 steps of
    ``derivative(x, u, out, parameters)`` (a numba function writing dx/dt into ``out``; ``parameters`` a float
    array it may read). The one RK4 loop of the simulator, for the nominal and the dispersed dynamics."""
    import numba

    @numba.njit
    def propagate(x, u, dt, steps, parameters):
        n = x.shape[0]
        k1, k2, k3, k4, trial = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        x = x.copy()
        for _ in range(steps):
            derivative(x, u, k1, parameters)
            for i in range(n):
                trial[i] = x[i] + 0.5 * dt * k1[i]
            derivative(trial, u, k2, parameters)
            for i in range(n):
                trial[i] = x[i] + 0.5 * dt * k2[i]
            derivative(trial, u, k3, parameters)
            for i in range(n):
                trial[i] = x[i] + dt * k3[i]
            derivative(trial, u, k4, parameters)
            for i in range(n):
                x[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        return x

    return propagate


def compiled_propagator(model: LandingModel):
    """numba function (x_model (n,), u, dt_model, steps, parameters) -> x_model after ``steps`` RK4 steps of the
    model's dynamics (``parameters`` unused); None without numba."""
    if model.name in _COMPILED:
        return _COMPILED[model.name]
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is in the requirements
        _COMPILED[model.name] = None
        return None
    dynamics = numba.njit(model.dynamics)

    @numba.njit
    def derivative(x, u, out, parameters):
        dynamics(x, u, out)

    _COMPILED[model.name] = compile_rk4(derivative)
    return _COMPILED[model.name]


_NO_PARAMETERS = np.empty(0)


def rk4_step(model: LandingModel, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of length ``dt`` [s] with the control ``u`` held constant."""
    f = model.state_derivative
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class Propagator:
    """``hold_and_propagate`` for one model, control period ``duration`` [s] and largest step ``physics_dt`` [s],
    prepared once (the step count, the unit scales, the control bounds): the same steps and the same arithmetic,
    so the same result to the last bit, with less work per call (the simulator calls it every tick).

    :raises ValueError: ``duration`` < 0 or ``physics_dt`` <= 0.
    """

    def __init__(self, *, model: LandingModel, duration: float, physics_dt: float) -> None:
        if duration < 0.0 or physics_dt <= 0.0:
            raise ValueError(f'need duration >= 0 and physics_dt > 0, got {duration}, {physics_dt}')
        self.model = model
        self.steps = max(1, int(np.ceil(duration / physics_dt - 1e-9)))
        self.dt = duration / self.steps
        self._dt_model = self.dt / model.time_scale_s
        self._scales = model.scales
        self._lower = np.asarray(model.control_lower, dtype=float)
        self._upper = np.asarray(model.control_upper, dtype=float)
        self._propagate = compiled_propagator(model)

    def __call__(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x propagated under ``u`` (clipped to the control bounds) held constant; SI in, SI out."""
        u = np.clip(np.asarray(u, dtype=float), self._lower, self._upper)  # model.clip_control
        x = np.asarray(x, dtype=float)
        if self._propagate is not None and np.isfinite(x).all() and np.isfinite(u).all():
            return self._propagate(x / self._scales, u, self._dt_model, self.steps, _NO_PARAMETERS) * self._scales
        for _ in range(self.steps):
            x = rk4_step(self.model, x, u, self.dt)
        return x


def hold_and_propagate(*, model: LandingModel, x: np.ndarray, u: np.ndarray,
                       duration: float, physics_dt: float) -> np.ndarray:
    """Propagate ``x`` for ``duration`` [s] under ``u`` held constant, in steps of at most ``physics_dt`` [s]."""
    return Propagator(model=model, duration=duration, physics_dt=physics_dt)(x, u)
