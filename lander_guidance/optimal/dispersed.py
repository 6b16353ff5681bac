"""The optimum of a dispersed vehicle: the reference that no guidance law can beat under a dispersion draw.

A dispersed landing (``lander_sim.dispersions``) flies a vehicle whose constants are not the nominal ones: for the
QUAD, the thrust applied is (1 + ε_T) u1 on a mass of (1 + ε_m) kg, the pitch rate applied (1 + ε_s) u2 + b, and
the gravity (1 + ε_g) g. The time (or cost) optimum of *that* vehicle from the same true initial state is what a
guidance law that knew the truth exactly could do at best; its excess over it is the guidance's loss, and the
excess of that optimum over the nominal one is what the dispersion costs whatever the guidance does.

The dispersed problem is the nominal one, posed in the control the actuators apply (the one a landing's cost is
taken on, ``evaluation.metrics.evaluate_landing``): the same dynamics and running cost, the bounds of the applied
control and the true gravity. For the QUAD: u1' = k u1 ∈ [k U1_MIN, k U1_MAX] with k = (1 + ε_T)/(1 + ε_m) (the
thrust acceleration's factor), u2' = (1 + ε_s) u2 + b ∈ [b - (1 + ε_s), b + (1 + ε_s)] (pitch-rate fractions of
C2), g' = (1 + ε_g) g. It is solved by the project's own indirect solver (``IndirectSolver``: the time-optimal
problem over its singular arcs, as the nominal one), warm from the nominal optimum where one is given.

The state latency, the control delay and the navigation noise have no place in it: an open-loop optimum from the
true initial state knows the state exactly and applies its control when it means to. They are losses of the
closed loop (the guidance's), not of the vehicle.
"""
from __future__ import annotations

import hashlib
import math
import types
from dataclasses import dataclass, replace

import numpy as np

from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.dispersions import DispersionSet, LandingErrors, landing_errors
from lander_sim.models import quad
from lander_sim.models.base import LandingModel, SingularArcLaw, jitable
from lander_sim.problems import Problem

DISPERSED_MODELS = ('quad',)  # the models whose dispersed vehicle ``dispersed_model`` can pose


def _rebound(module: types.ModuleType, constants: dict[str, float]) -> dict[str, object]:
    """Every function defined in ``module``, compiled against a copy of its globals with ``constants`` replaced
    (each registered for numba as the module's own are); the functions call each other's copies."""
    namespace = dict(vars(module))
    unknown = sorted(set(constants) - set(namespace))
    if unknown:
        raise ValueError(f'{module.__name__} has no constant(s) {", ".join(unknown)}')
    namespace.update(constants)
    for name, value in vars(module).items():
        source = getattr(value, 'py_func', value)
        if isinstance(source, types.FunctionType) and source.__module__ == module.__name__:
            namespace[name] = jitable(types.FunctionType(source.__code__, namespace, name, source.__defaults__,
                                                         source.__closure__))
    return namespace


def _checked_errors(errors: LandingErrors) -> None:
    values = errors.as_dict()
    if not all(math.isfinite(v) for v in values.values()):
        raise ValueError(f'landing errors must be finite, got {values}')
    for name in ('thrust_scale', 'steering_scale', 'mass_ratio', 'isp_ratio', 'gravity_ratio'):
        if values[name] <= 0.0:
            raise ValueError(f'{name} must be > 0 (a factor 1 + ε), got {values[name]!r}')
    if abs(errors.steering_bias) >= errors.steering_scale:
        raise ValueError(f'a steering bias {errors.steering_bias!r} at or beyond the steering scale '
                         f'{errors.steering_scale!r} leaves no steering of both signs')


def dispersed_model(*, model: LandingModel, errors: LandingErrors) -> LandingModel:
    """The vehicle of one dispersion draw (module docstring), in the control its actuators apply.

    :param model: the nominal model (one of ``DISPERSED_MODELS``).
    :param errors: the draw's constant errors (``lander_sim.dispersions.landing_errors``): factors 1 + ε, the
        steering bias in control units.
    :returns: a model of its own name (every compiled kernel is its own); with no errors, the nominal arithmetic.
    :raises ValueError: another model, or errors that are not a vehicle (a factor <= 0, a bias beyond the scale).
    """
    if model.name not in DISPERSED_MODELS:
        raise ValueError(f'the dispersed vehicle of model {model.name!r} is not posed; '
                         f'known: {", ".join(DISPERSED_MODELS)}')
    _checked_errors(errors)
    thrust = errors.thrust_scale / errors.mass_ratio
    scale, bias = errors.steering_scale, errors.steering_bias
    constants = {'U1_MIN': thrust * quad.U1_MIN, 'U1_MAX': thrust * quad.U1_MAX,
                 'U2_MIN': bias + scale * quad.U2_MIN, 'U2_MAX': bias + scale * quad.U2_MAX,
                 'GRAVITY': errors.gravity_ratio * quad.GRAVITY}
    f = _rebound(quad, constants)
    law = model.singular_arc
    digest = hashlib.sha1(repr(sorted((k, float(v)) for k, v in constants.items())).encode()).hexdigest()[:16]
    name = f'quad_dispersed_{digest}'  # a name of the constants: the compiled kernels and transcriptions are keyed by it
    return replace(
        model, name=name,
        control_lower=(constants['U1_MIN'], constants['U2_MIN']),
        control_upper=(constants['U1_MAX'], constants['U2_MAX']),
        parameters={**model.parameters, 'u1_min': constants['U1_MIN'], 'u1_max': constants['U1_MAX'],
                    'u2_min': constants['U2_MIN'], 'u2_max': constants['U2_MAX'],
                    'gravity_m_s2': constants['GRAVITY']},
        dynamics=f['dynamics'], optimal_control=f['optimal_control'], augmented_rhs=f['augmented_rhs'],
        rhs_with_control=f['rhs_with_control'], switching_functions=f['switching_functions'],
        hamiltonian=f['hamiltonian'], running_cost=f['running_cost'],
        control_guess=(quad.MASS * constants['GRAVITY'] / quad.C1, 0.0),
        singular_arc=SingularArcLaw(control_index=law.control_index, switching=f['pitch_switching'],
                                    switching_rate=f['pitch_switching_rate'], control=f['singular_u2_control'],
                                    secondary_index=law.secondary_index,
                                    secondary_switching=f['thrust_switching']))


def dispersed_problem(*, problem: Problem, errors: LandingErrors) -> Problem:
    """``problem`` flown by the vehicle of ``errors`` (``dispersed_model``): the same objective, tolerances and
    solver settings."""
    return replace(problem, model=dispersed_model(model=problem.model, errors=errors))


@dataclass(frozen=True, kw_only=True)
class DispersedOptimum:
    """The optimum of one draw's vehicle: its problem, the draw, the solution and whether it passed the solver's
    acceptance; ``dense`` (times [s], rows of x [SI] and λ, ∫L dt) when it did."""

    problem: Problem
    errors: LandingErrors
    solution: OptimalSolution
    accepted: bool
    dense: tuple[np.ndarray, np.ndarray, np.ndarray] | None

    @property
    def cost(self) -> float:
        """The optimal cost (QUAD-TOC: the landing time [s]); NaN when not accepted."""
        return float(self.solution.cost) if self.accepted else math.nan


def dispersed_optimum(*, problem: Problem, dispersions: DispersionSet, seed: np.random.SeedSequence,
                      initial_state: np.ndarray, nominal: OptimalSolution | None = None) -> DispersedOptimum:
    """The optimum of the vehicle that landing ``seed`` flies under ``dispersions`` (module docstring).

    :param problem: the nominal problem.
    :param dispersions: the 1σ set at the level flown (its constant errors only are used).
    :param seed: the landing's seed sequence (``lander_sim.dispersions.landing_seed``): the same draw its
        ``DispersedPlant`` flies.
    :param initial_state: the true initial state x0 [SI].
    :param nominal: the nominal optimum from ``initial_state``, the warm start (its arcs); without it, cold.
    :returns: the solve, its acceptance (``AcceptanceCriteria``) and its dense trajectory.
    :raises ValueError: a model whose dispersed vehicle is not posed (``DISPERSED_MODELS``).
    """
    from lander_guidance.optimal.solve import IndirectSolver

    errors = landing_errors(dispersions=dispersions.checked_for(problem.model), model=problem.model, seed=seed)
    vehicle = dispersed_problem(problem=problem, errors=errors)
    solver = IndirectSolver(problem=vehicle)
    solution = solver.solve(initial_state=np.asarray(initial_state, dtype=float), previous=nominal)
    accepted = solver.criteria.rejects(solution) is None
    return DispersedOptimum(problem=vehicle, errors=errors, solution=solution, accepted=accepted,
                            dense=solver.dense_trajectory(solution) if accepted else None)
