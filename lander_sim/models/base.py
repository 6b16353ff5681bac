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
class SingularArcLaw:
    """The control on a singular arc of a bang-bang control (α = 1), where its switching function σ ≡ 0.

    On such an arc H is linear in the control and the minimum principle leaves it undetermined; keeping
    σ = σ̇ = 0 (σ̈ = 0) determines it. Functions (``y`` the state followed by the costate, model units):

    - ``switching(y, alpha)``: σ, whose sign gives the bang-bang control (σ < 0: upper bound, σ > 0: lower).
    - ``switching_rate(y, alpha)``: dσ/dt along the extremal, where it does not depend on the control.
    - ``control(y, alpha, out)``: writes the whole control on the arc (the singular value of
      ``control_index`` from σ̈ = 0, the others by their own laws).
    - ``secondary_switching(y, alpha)`` (with ``secondary_index``, where a second control is bang-bang at α = 1
      and has no singular arcs, QUAD's thrust): its switching function, same sign convention; the shooting
      then gives each arc a mode of that control too, and places its switches as junctions.
    """

    control_index: int
    switching: Callable
    switching_rate: Callable
    control: Callable
    secondary_index: int | None = None
    secondary_switching: Callable | None = None


@dataclass(frozen=True, kw_only=True, eq=False)
class LandingModel:
    """A 2-D landing model: state and control layout, bounds, target, and the Pontryagin pieces.

    Every function is written on scalars with ``math`` so that the same source runs in plain Python
    (simulator, tests) and compiles with numba (shooting).

    Units. The functions work in *model units*: one model unit of state i is ``state_scales[i]`` in SI,
    one of time ``time_scale_s`` seconds (QUAD: all 1, SI itself; the spacecraft: 1000 m, 100 m/s,
    10,000 kg, 10 s). Controls are dimensionless (fractions of a bound, or radians) in both. Everything a
    user sees (initial area, target, simulator, topics, datasets) is SI; ``to_model_units`` and
    ``to_si`` are the one place where the two meet. Costates exist only in model units.

    Final conditions: ``target`` gives x_i(t_f) in SI; a NaN entry marks a free final state (mass),
    for which transversality gives λ_i(t_f) = 0 instead.

    Functions (``y`` is the state followed by the costate, ``alpha`` the homotopy parameter):

    - ``dynamics(x, u, out)``: writes dx/dt into ``out``.
    - ``optimal_control(y, alpha, out)``: writes u*(x, λ, α), the minimiser of H over the control box.
    - ``augmented_rhs(y, alpha, out)``: writes d(x, λ)/dt with u = u*(x, λ, α) and λ' = -∂H/∂x.
    - ``rhs_with_control(y, u, alpha, out)``: the same at a given control u (λ' = -∂H/∂x at fixed u);
      the integrators use it to continue an arc exactly up to a switch of a bang-bang control.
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
    rhs_with_control: Callable
    switching_functions: Callable
    n_switching: int
    hamiltonian: Callable
    running_cost: Callable
    angular_rate_indices: tuple[int, ...] = ()
    state_scales: tuple[float, ...] | None = None  # SI per model unit, per state (None: all 1)
    time_scale_s: float = 1.0  # seconds per model unit of time
    control_guess: tuple[float, ...] | None = None  # a feasible constant control for cold starts (hover)
    bang_bang_controls: tuple[int, ...] = ()  # controls that are bang-bang at α = 1 (piecewise constant)
    singular_arc: SingularArcLaw | None = None  # the control law where a bang-bang control is singular
    thrust_axis: Callable | None = None  # (x (…, n), u (…, m)) -> angle [rad] of the thrust from the vertical

    def __post_init__(self) -> None:
        n = len(self.state_names)
        for field_name in ('state_units', 'target', 'initial_area_lower', 'initial_area_upper'):
            if len(getattr(self, field_name)) != n:
                raise ValueError(f'{self.name}: {field_name} needs {n} entries')
        if self.state_scales is not None and len(self.state_scales) != n:
            raise ValueError(f'{self.name}: state_scales needs {n} entries')

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def n_control(self) -> int:
        return len(self.control_names)

    @property
    def scales(self) -> np.ndarray:
        """SI value of one model unit of each state (n_state,)."""
        if self.state_scales is None:
            return np.ones(self.n_state)
        return np.asarray(self.state_scales, dtype=float)

    @property
    def free_final_indices(self) -> tuple[int, ...]:
        """States left free at t_f (NaN in ``target``): their costates vanish there."""
        return tuple(i for i, value in enumerate(self.target) if value != value)

    @property
    def fixed_final_indices(self) -> tuple[int, ...]:
        return tuple(i for i, value in enumerate(self.target) if value == value)

    @property
    def fixed_target_model_units(self) -> np.ndarray:
        """x_i(t_f) of the fixed final states (``fixed_final_indices``), in model units."""
        fixed = list(self.fixed_final_indices)
        return np.asarray(self.target, dtype=float)[fixed] / self.scales[fixed]

    def to_model_units(self, x: np.ndarray) -> np.ndarray:
        """SI states (…, n_state) -> model units."""
        return np.asarray(x, dtype=float) / self.scales

    def to_si(self, x: np.ndarray) -> np.ndarray:
        """Model-unit states (…, n_state) -> SI."""
        return np.asarray(x, dtype=float) * self.scales

    def state_derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dx/dt [SI units per second] for one SI state ``x`` (n_state,) under control ``u`` (n_control,)."""
        out = np.empty(self.n_state)
        self.dynamics(self.to_model_units(x), np.asarray(u, dtype=float), out)
        return out * (self.scales / self.time_scale_s)

    def clip_control(self, u: np.ndarray) -> np.ndarray:
        """Project a control (…, n_control) onto the admissible box."""
        return np.clip(u, self.control_lower, self.control_upper)

    def in_initial_area(self, x: np.ndarray) -> bool:
        """True when ``x`` lies in the initialization area A (bounds included)."""
        x = np.asarray(x, dtype=float)
        return bool(np.all(x >= self.initial_area_lower) and np.all(x <= self.initial_area_upper))
