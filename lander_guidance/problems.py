"""Optimal control problems: a landing model, an objective (α) and the success tolerances."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lander_sim.episode import EpisodeLimits
from lander_sim.models import LandingModel, get_model


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """Success region around the target (paper, table of tolerances): SI units."""

    position_m: float
    velocity_m_s: float
    angle_rad: float


@dataclass(frozen=True, kw_only=True)
class Problem:
    """A landing problem: ``model`` driven to its target minimising ∫L(u, α) dt, free final time."""

    name: str
    model: LandingModel
    alpha: float
    tolerances: Tolerances
    episode_limits: EpisodeLimits

    @property
    def slug(self) -> str:
        """File-system form of the name: 'quad-qc' -> 'quad_qc'."""
        return self.name.replace('-', '_')

    def target_distances(self, states: np.ndarray) -> np.ndarray:
        """Distances to the target (…, 3): |r| [m], |v| [m/s], |θ| [rad] (groups as the model defines)."""
        m = self.model
        error = np.asarray(states, dtype=float) - np.asarray(m.target)
        groups = (m.position_indices, m.velocity_indices, m.angle_indices)
        return np.stack([np.linalg.norm(error[..., list(g)], axis=-1) for g in groups], axis=-1)

    def tolerance_units_distance(self, states: np.ndarray) -> np.ndarray:
        """Distance to the target in tolerance units: sqrt((|r|/τr)² + (|v|/τv)² + (|θ|/τθ)²)."""
        scaled = self.target_distances(states) / self.tolerance_vector
        return np.linalg.norm(scaled, axis=-1)

    def in_success_region(self, state: np.ndarray) -> bool:
        """True when |r| <= τr, |v| <= τv and |θ| <= τθ."""
        return bool(np.all(self.target_distances(state) <= self.tolerance_vector))

    @property
    def tolerance_vector(self) -> np.ndarray:
        t = self.tolerances
        return np.array([t.position_m, t.velocity_m_s, t.angle_rad])

    def running_cost(self, controls: np.ndarray) -> np.ndarray:
        """L along an array of controls (…, n_control)."""
        controls = np.asarray(controls, dtype=float)
        flat = controls.reshape(-1, controls.shape[-1])
        values = np.array([self.model.running_cost(u, self.alpha) for u in flat])
        return values.reshape(controls.shape[:-1])


PROBLEMS: dict[str, Problem] = {
    'quad-qc': Problem(
        name='quad-qc',
        model=get_model('quad'),
        alpha=0.0,
        tolerances=Tolerances(position_m=0.1, velocity_m_s=0.1, angle_rad=math.radians(1.0)),
        # optimal t_f is 1.4-3.6 s from A; a crash is 1 m (ten position tolerances) below the landing point
        episode_limits=EpisodeLimits(floor_altitude_m=-1.0, time_limit_s=30.0, after_target_s=2.0),
    ),
}


def get_problem(name: str) -> Problem:
    """The problem called ``name`` (e.g. 'quad-qc'); ValueError listing the known ones otherwise."""
    try:
        return PROBLEMS[name]
    except KeyError:
        raise ValueError(f'unknown problem {name!r}; known: {", ".join(sorted(PROBLEMS))}') from None
