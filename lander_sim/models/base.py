"""What every landing model defines once, and every other part of the system reads from it."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

try:  # the model functions compile inline into the shooting kernels; plain Python elsewhere
    from numba.extending import register_jitable as jitable
except ImportError:  # pragma: no cover - numba is a core dependency of the solver only
    def jitable(function):
        return function


@dataclass(frozen=True, kw_only=True, eq=False)
class LandingModel:
    """A 2-D landing model: state and control layout, bounds, target, and the Pontryagin pieces.

    Every function is written on scalars with ``math`` so that the same source runs in plain Python
    (simulator, tests) and compiles with numba (shooting). Units are SI unless ``scales`` says otherwise.

    Functions (``y`` is the state followed by the costate, ``alpha`` the homotopy parameter):

    - ``dynamics(x, u, out)``: writes dx/dt into ``out``.
    - ``optimal_control(y, alpha, out)``: writes u*(x, λ, α), the minimiser of H over the control box.
    - ``augmented_rhs(y, alpha, out)``: writes d(x, λ)/dt with u = u*(x, λ, α) and λ' = -∂H/∂x.
    - ``switching_functions(y, alpha, out)``: writes ``n_switching`` functions whose sign changes mark the
      kinks or jumps of u*(t) (a control meeting a bound, a bang-bang switch); integrators stop on them.
    - ``hamiltonian(y, u, alpha)``: H = L(u) + λ·f(x, u).
    - ``running_cost(u, alpha)``: L(u).
    """

    name: str
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    control_names: tuple[str, ...]
    control_units: tuple[str, ...]
    control_lower: tuple[float, ...]
    control_upper: tuple[float, ...]
    target: tuple[float, ...]
    initial_area_lower: tuple[float, ...]
    initial_area_upper: tuple[float, ...]
    position_indices: tuple[int, ...]
    velocity_indices: tuple[int, ...]
    angle_indices: tuple[int, ...]
    altitude_index: int
    parameters: dict
    dynamics: Callable
    optimal_control: Callable
    augmented_rhs: Callable
    switching_functions: Callable
    n_switching: int
    hamiltonian: Callable
    running_cost: Callable

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def n_control(self) -> int:
        return len(self.control_names)

    def state_derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dx/dt for one state ``x`` (n_state,) under control ``u`` (n_control,)."""
        out = np.empty(self.n_state)
        self.dynamics(np.asarray(x, dtype=float), np.asarray(u, dtype=float), out)
        return out

    def clip_control(self, u: np.ndarray) -> np.ndarray:
        """Project a control (…, n_control) onto the admissible box."""
        return np.clip(u, self.control_lower, self.control_upper)

    def in_initial_area(self, x: np.ndarray) -> bool:
        """True when ``x`` lies in the initialization area A (bounds included)."""
        x = np.asarray(x, dtype=float)
        return bool(np.all(x >= self.initial_area_lower) and np.all(x <= self.initial_area_upper))
