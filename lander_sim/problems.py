"""Optimal control problems: a landing model, an objective (α) and the success tolerances."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from lander_sim.episode import EpisodeLimits
from lander_sim.models import LandingModel, get_model

DEFAULT_STATE_FRACTION = 0.7  # where in each range of A the default initial state lies, if not given


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """Success region around the target (paper, table of tolerances): SI units; ``math.inf`` where the
    model has no such state (SSC has no attitude)."""

    position_m: float
    velocity_m_s: float
    angle_rad: float
    angular_rate_rad_s: float = math.inf


@dataclass(frozen=True, kw_only=True)
class Problem:
    """A landing problem: ``model`` driven to its target minimising ∫L(u, α) dt, free final time.

    ``walk_start_lower``/``upper`` (SI, default the initial area A) bound the first state of each random
    walk; TVR starts its walks from a vertical descent, as the paper does. ``shooting_segments`` is the
    number of multiple-shooting segments (1: single shooting), each integrated in
    ``shooting_steps_per_segment`` fixed steps of ``shooting_integrator`` (``optimal.kernels``).
    ``walk_rescue`` is how a failed warm walk step is retried (``lander_guidance.data.walks.RESCUES``).
    ``note`` documents choices that depart from the paper. ``regularised_alpha`` (QUAD-TOC): an α < 1 whose
    smooth extremal the solver returns, flagged as not converged, where the extremal of α = 1 with its arcs
    cannot be found.
    """

    name: str
    model: LandingModel
    alpha: float
    tolerances: Tolerances
    episode_limits: EpisodeLimits
    shooting_segments: int = 10
    shooting_steps_per_segment: int = 200
    shooting_integrator: str = 'rk4'
    walk_start_lower: tuple[float, ...] | None = None
    walk_start_upper: tuple[float, ...] | None = None
    walk_rescue: str = 'cold-and-homotopy'
    demo_initial_state: tuple[float, ...] | None = None
    area_extension: dict[str, tuple[float, float]] | None = None  # state -> (below, above) per level, SI
    note: str = ''
    regularised_alpha: float | None = None

    def extended_area(self, level: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (SI) of A_level: A widened ``level`` times by ``area_extension`` (paper, generalisation;
        A_0 = A). ValueError for a negative level or a problem without extensions."""
        if level < 0 or (level > 0 and not self.area_extension):
            raise ValueError(f'{self.name}: no area A{level}')
        lower = np.asarray(self.model.initial_area_lower, dtype=float).copy()
        upper = np.asarray(self.model.initial_area_upper, dtype=float).copy()
        for name, (below, above) in (self.area_extension or {}).items():
            i = self.model.state_names.index(name)
            lower[i] -= level * below
            upper[i] += level * above
        return lower, upper

    def extended_limits(self, level: int) -> EpisodeLimits:
        """The episode limits for starts in A_level: the crash floor lowered with the area's altitude bound."""
        below = (self.area_extension or {}).get(self.model.state_names[self.model.altitude_index], (0.0, 0.0))[0]
        return replace(self.episode_limits,
                       floor_altitude_m=self.episode_limits.floor_altitude_m - level * below)

    @property
    def default_initial_state(self) -> np.ndarray:
        """The fixed state in A (SI) a run starts from when none is given: ``demo_initial_state``, else the
        point at 70 % of each range of A (off the symmetric centre)."""
        if self.demo_initial_state is not None:
            return np.asarray(self.demo_initial_state, dtype=float)
        lower = np.asarray(self.model.initial_area_lower, dtype=float)
        upper = np.asarray(self.model.initial_area_upper, dtype=float)
        return lower + DEFAULT_STATE_FRACTION * (upper - lower)

    @property
    def walk_start_area(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (SI) of the first state of a random walk."""
        m = self.model
        lower = m.initial_area_lower if self.walk_start_lower is None else self.walk_start_lower
        upper = m.initial_area_upper if self.walk_start_upper is None else self.walk_start_upper
        return np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)

    @property
    def slug(self) -> str:
        """File-system form of the name: 'quad-qc' -> 'quad_qc'."""
        return self.name.replace('-', '_')

    @property
    def distance_groups(self) -> tuple[tuple[int, ...], ...]:
        """State groups measured against the tolerances: position, velocity, angle (and angular rate)."""
        m = self.model
        groups = (m.position_indices, m.velocity_indices, m.angle_indices)
        return groups + ((m.angular_rate_indices,) if m.angular_rate_indices else ())

    def target_distances(self, states: np.ndarray) -> np.ndarray:
        """Distances to the target (…, 3 or 4): |r| [m], |v| [m/s], |θ| [rad] (0 without attitude), and
        |ω| [rad/s] where the model has it."""
        m = self.model
        error = np.asarray(states, dtype=float) - np.nan_to_num(np.asarray(m.target, dtype=float))
        return np.stack([np.linalg.norm(error[..., list(g)], axis=-1) for g in self.distance_groups], axis=-1)

    def tolerance_units_distance(self, states: np.ndarray) -> np.ndarray:
        """Distance to the target in tolerance units: sqrt((|r|/τr)² + (|v|/τv)² + (|θ|/τθ)² [+ (|ω|/τω)²])."""
        scaled = self.target_distances(states) / self.tolerance_vector
        return np.linalg.norm(scaled, axis=-1)

    def in_success_region(self, state: np.ndarray) -> bool:
        """True when |r| <= τr, |v| <= τv and |θ| <= τθ (and |ω| <= τω): ``target_distances`` against the
        tolerances, on Python floats (it runs at every control tick)."""
        values = [float(v) for v in state]
        for group, tolerance in self._success_checks:
            if math.sqrt(sum((values[i] - target) ** 2 for i, target in group)) > tolerance:
                return False
        return True

    @functools.cached_property
    def _success_checks(self) -> tuple[tuple[tuple[tuple[int, float], ...], float], ...]:
        target = np.nan_to_num(np.asarray(self.model.target, dtype=float))
        return tuple((tuple((i, float(target[i])) for i in group), float(tolerance))
                     for group, tolerance in zip(self.distance_groups, self.tolerance_vector))

    @property
    def tolerance_vector(self) -> np.ndarray:
        t = self.tolerances
        values = [t.position_m, t.velocity_m_s, t.angle_rad]
        if self.model.angular_rate_indices:
            values.append(t.angular_rate_rad_s)
        return np.array(values)

    def running_cost(self, controls: np.ndarray) -> np.ndarray:
        """L along an array of controls (…, n_control)."""
        controls = np.asarray(controls, dtype=float)
        flat = controls.reshape(-1, controls.shape[-1])
        values = np.array([self.model.running_cost(u, self.alpha) for u in flat])
        return values.reshape(controls.shape[:-1])


QUAD_TOLERANCES = Tolerances(position_m=0.1, velocity_m_s=0.1, angle_rad=math.radians(1.0))
# optimal t_f is 1.4-3.6 s from A; a crash is 1 m (ten position tolerances) below the landing point
QUAD_LIMITS = EpisodeLimits(floor_altitude_m=-1.0, time_limit_s=30.0, after_target_s=2.0)
SPACECRAFT_TOLERANCES = Tolerances(position_m=10.0, velocity_m_s=0.7, angle_rad=math.radians(1.0))
TVR_TOLERANCES = Tolerances(position_m=10.0, velocity_m_s=0.7, angle_rad=math.radians(0.02),
                            angular_rate_rad_s=math.radians(0.004))
# lunar landings from A take 20-100 s; a crash is 100 m (ten position tolerances) below the target
SPACECRAFT_LIMITS = EpisodeLimits(floor_altitude_m=-100.0, time_limit_s=300.0, after_target_s=10.0)
# The grids: the fewest steps at which an independent DOP853 re-integration (optimal/verify.py) of
# solved extremals stays 10x or more below the 1e-6 acceptance limits (measured on 4 states per problem,
# worst final-state error or defect). QUAD-QC: RK4 gave 6e-8 at 100 steps per segment (1e-6 at 50), but at
# 100 the |H| of about 1 walk step in 500 exceeded 1e-6, and 150 steps still had |H| up to 4.4e-7 on 200
# states; the 8th-order stepper at 20 steps has |H| at most 3.6e-8 on the same 200, and a residual costs
# 0.43 of RK4's at 150 (at 10 steps 0.23, but |H| up to 3.6e-7; bench/shooting_grids.py, RESULTS.md). QUAD-TOC: RK4, 9e-9
# at 100 (1.2e-7 at 50). The spacecraft: RK4, 4e-9 at 20 (1.5e-8 at 10), their thrust saturating or
# bang-bang with every switch located. The landers are well conditioned (ERRATA.md); 10 segments still beat single
# shooting on the bang-bang extremals (measured: 20 of 20 SSC-MOC solves against 17 of 20).
QUAD_QC_SHOOTING = {'shooting_segments': 10, 'shooting_steps_per_segment': 20, 'shooting_integrator': 'rk8'}
QUAD_TOC_SHOOTING = {'shooting_segments': 20, 'shooting_steps_per_segment': 100}
SPACECRAFT_SHOOTING = {'shooting_segments': 10, 'shooting_steps_per_segment': 20}
# QUAD-TOC: u2 has singular arcs at α = 1 (ERRATA.md), solved by shooting over arc structures; where that fails
# the extremal of α = 1 - ε stands in, flagged (it lands 0.45-1.64 % later than the time-optimal one, RESULTS.md)
QUAD_TOC_EPSILON = 1e-3
QUAD_DEMO_STATE = (3.0, 12.0, 0.5, -0.5, 0.1)  # x [m], z [m], vx [m/s], vz [m/s], θ [rad]


# The initial area A and the paper's extensions of it, by name: the level of Problem.extended_area.
AREA_LEVELS = {'A': 0, 'A1': 1, 'A2': 2}
# The paper's extensions of A for its generalisation table, per level (A1, A2): quad 5 m in x and z; the landers
# 100 m in x and 1,000 m in z. Our reading: both ways for the quad (the paper shows starts below the landing
# point), upwards only in z for the landers (A starts 500 m above the ground).
AREA_EXTENSIONS = {
    'quad': {'x': (5.0, 5.0), 'z': (5.0, 5.0)},
    'ssc': {'x': (100.0, 100.0), 'z': (0.0, 1000.0)},
    'rwsc': {'x': (100.0, 100.0), 'z': (0.0, 1000.0)},
    'tvr': {'x': (100.0, 100.0), 'z': (0.0, 1000.0)},
}


def _problem(name: str, model: str, alpha: float, tolerances: Tolerances, limits: EpisodeLimits,
             **extra) -> Problem:
    return Problem(name=name, model=get_model(model), alpha=alpha, tolerances=tolerances,
                   episode_limits=limits, area_extension=AREA_EXTENSIONS.get(model), **extra)


def _tvr_walk_start() -> dict:
    """TVR walks start from a vertical descent (x = vx = θ = ω = 0), the rest uniform in A (paper)."""
    model = get_model('tvr')
    lower, upper = list(model.initial_area_lower), list(model.initial_area_upper)
    for name in ('x', 'vx', 'theta', 'omega'):
        i = model.state_names.index(name)
        lower[i] = upper[i] = 0.0
    return {'walk_start_lower': tuple(lower), 'walk_start_upper': tuple(upper)}


PROBLEMS: dict[str, Problem] = {p.name: p for p in (
    _problem('quad-qc', 'quad', 0.0, QUAD_TOLERANCES, QUAD_LIMITS, **QUAD_QC_SHOOTING,
             demo_initial_state=QUAD_DEMO_STATE),
    _problem('quad-toc', 'quad', 1.0, QUAD_TOLERANCES, QUAD_LIMITS,
             **QUAD_TOC_SHOOTING, demo_initial_state=QUAD_DEMO_STATE, regularised_alpha=1.0 - QUAD_TOC_EPSILON,
             note='time-optimal (alpha = 1): both controls bang-bang, u2 with singular arcs, shot over arc '
                  f'structures; where that fails, the extremal of alpha = 1 - {QUAD_TOC_EPSILON:g} (a running '
                  f'cost of 1 + {QUAD_TOC_EPSILON / (1 - QUAD_TOC_EPSILON):.4g} x the quadratic one, up to a '
                  'constant factor) is returned, flagged as not converged'),
    _problem('ssc-qc', 'ssc', 0.0, SPACECRAFT_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING),
    _problem('ssc-moc', 'ssc', 1.0, SPACECRAFT_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING),
    _problem('rwsc-qc', 'rwsc', 0.0, SPACECRAFT_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING),
    _problem('rwsc-moc', 'rwsc', 1.0, SPACECRAFT_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING),
    _problem('tvr-qc', 'tvr', 0.0, TVR_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING,
             **_tvr_walk_start()),
    # bench/walk_rescue.py --problems tvr-moc --walks 40 (RESULTS.md): of 39 failed warm steps the cold retry
    # solved 6, with the continuation in α 10 (180 s of retries); the walks are 6-10 % longer with retries,
    # but without them they run 7.9x faster than with both and 3.1x faster than with the cold retry alone
    _problem('tvr-moc', 'tvr', 1.0, TVR_TOLERANCES, SPACECRAFT_LIMITS, **SPACECRAFT_SHOOTING,
             **_tvr_walk_start(), walk_rescue='none'),
)}


def get_problem(name: str) -> Problem:
    """The problem called ``name`` (e.g. 'quad-qc'); ValueError listing the known ones otherwise."""
    try:
        return PROBLEMS[name]
    except KeyError:
        raise ValueError(f'unknown problem {name!r}; known: {", ".join(sorted(PROBLEMS))}') from None
