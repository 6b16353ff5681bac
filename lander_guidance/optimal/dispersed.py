"""The optimum of a dispersed vehicle: the reference that no guidance law can beat under a dispersion draw.

A dispersed landing (``lander_sim.dispersions``) flies a vehicle whose constants are not the nominal ones: for the
QUAD, the thrust applied is (1 + ε_T) u1 on a mass of (1 + ε_m) kg, the pitch rate applied (1 + ε_s) u2 + b, and
the gravity (1 + ε_g) g; for the SSC, the thrust (1 + ε_T) c1 u1, the exhaust speed (1 + ε_Isp) c2 and the gravity
(1 + ε_g) g. The optimum of *that* vehicle from the same true initial state is what a guidance law that knew the
truth exactly could do at best: a flight's excess over it is the guidance's loss, and the excess of that optimum
over the nominal one is what the dispersion costs whatever the guidance does.

The dispersed problem is the nominal one with those constants (``vehicle_posing``): the same objective, target
and tolerances, its cost taken as a landing's is (``evaluation.metrics.evaluate_landing``: the nominal running cost
of the control the actuators applied). It is solved by the project's own indirect solver (``IndirectSolver``:
QUAD-TOC over its singular arcs, as the nominal problem), warm from the nominal optimum where one is given.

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
from lander_sim.models import quad, ssc
from lander_sim.models.base import LandingModel, jitable
from lander_sim.problems import Problem

DISPERSED_MODELS = ('quad', 'ssc')  # the models whose dispersed vehicle ``dispersed_model`` poses
FUNCTION_FIELDS = ('dynamics', 'optimal_control', 'augmented_rhs', 'rhs_with_control', 'switching_functions',
                   'hamiltonian', 'running_cost', 'thrust_axis')  # a model's functions, each its module's own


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


def check_dispersed_model(model: LandingModel) -> None:
    """ValueError unless ``model``'s dispersed vehicle is posed (``DISPERSED_MODELS``)."""
    if model.name not in DISPERSED_MODELS:
        raise ValueError(f'the dispersed vehicle of model {model.name!r} is not posed; '
                         f'known: {", ".join(DISPERSED_MODELS)}')


def _checked_errors(errors: LandingErrors) -> None:
    values = errors.as_dict()
    if not all(math.isfinite(v) for v in values.values()):
        raise ValueError(f'landing errors must be finite, got {values}')
    for name in ('thrust_scale', 'steering_scale', 'mass_ratio', 'isp_ratio', 'gravity_ratio'):
        if values[name] <= 0.0:
            raise ValueError(f'{name} must be > 0 (a factor 1 + ε), got {values[name]!r}')


@dataclass(frozen=True, kw_only=True)
class VehiclePosing:
    """How one draw's vehicle differs from the nominal model: ``constants`` of the model's module replaced, its
    control bounds, and ``cost_factor``, a landing's cost (the nominal running cost of the applied control) per
    unit of the posed problem's own cost."""

    module: types.ModuleType
    constants: dict[str, float]
    control_lower: tuple[float, ...]
    control_upper: tuple[float, ...]
    cost_factor: float = 1.0


def vehicle_posing(*, model: LandingModel, errors: LandingErrors) -> VehiclePosing:
    """The posing of ``errors``' vehicle for ``model`` (module docstring).

    QUAD, in the applied control: u1' = k u1, k = (1 + ε_T)/(1 + ε_m), u2' = (1 + ε_s) u2 + b, g' = (1 + ε_g) g.
    SSC, in the commanded control: c1' = (1 + ε_T) c1, c2' = (1 + ε_Isp) c2 (the mass flow 1/(1 + ε_Isp) of the
    nominal), g' = (1 + ε_g) g; the mass error is the navigation's belief, not the vehicle's, and the steering
    errors leave the thrust direction free over the whole circle, so neither changes the optimum. A landing's cost
    (c1 (1 + ε_T) u1 / c2, the nominal c2) is then 1 + ε_Isp times the posed problem's (its true propellant).
    """
    check_dispersed_model(model)
    if model.name == 'quad':
        thrust = errors.thrust_scale / errors.mass_ratio
        scale, bias = errors.steering_scale, errors.steering_bias
        if abs(bias) >= scale:
            raise ValueError(f'a pitch-rate bias {bias!r} at or beyond the steering scale {scale!r} leaves no '
                             'pitch rate of both signs')
        constants = {'U1_MIN': thrust * quad.U1_MIN, 'U1_MAX': thrust * quad.U1_MAX,
                     'U2_MIN': bias + scale * quad.U2_MIN, 'U2_MAX': bias + scale * quad.U2_MAX,
                     'GRAVITY': errors.gravity_ratio * quad.GRAVITY}
        return VehiclePosing(module=quad, constants=constants,
                             control_lower=(constants['U1_MIN'], constants['U2_MIN']),
                             control_upper=(constants['U1_MAX'], constants['U2_MAX']))
    constants = {'C1': errors.thrust_scale * ssc.C1, 'C2': errors.isp_ratio * ssc.C2,  # the SSC
                 'GRAVITY': errors.gravity_ratio * ssc.GRAVITY}
    return VehiclePosing(module=ssc, constants=constants, control_lower=model.control_lower,
                         control_upper=model.control_upper, cost_factor=errors.isp_ratio)


def dispersed_model(*, model: LandingModel, errors: LandingErrors) -> LandingModel:
    """The vehicle of one dispersion draw (``vehicle_posing``).

    :param model: the nominal model (one of ``DISPERSED_MODELS``).
    :param errors: the draw's constant errors (``lander_sim.dispersions.landing_errors``): factors 1 + ε, the
        steering bias in control units.
    :returns: a model of its own name (every compiled kernel is its own); with no errors, the nominal arithmetic.
    :raises ValueError: another model, or errors that are not a vehicle (a factor <= 0, a bias beyond the scale).
    """
    check_dispersed_model(model)
    _checked_errors(errors)
    posing = vehicle_posing(model=model, errors=errors)
    f = _rebound(posing.module, posing.constants)
    functions = {name: f[getattr(model, name).__name__] for name in FUNCTION_FIELDS if getattr(model, name) is not None}
    law = model.singular_arc
    if law is not None:
        functions['singular_arc'] = replace(
            law, switching=f[law.switching.__name__], switching_rate=f[law.switching_rate.__name__],
            control=f[law.control.__name__],
            secondary_switching=None if law.secondary_switching is None else f[law.secondary_switching.__name__])
    constants = sorted((k, float(v)) for k, v in posing.constants.items())
    digest = hashlib.sha1(repr(constants).encode()).hexdigest()[:16]
    guess = model.control_guess
    if model.name == 'quad':  # hover, in the applied thrust fraction
        guess = (quad.MASS * posing.constants['GRAVITY'] / quad.C1, 0.0)
    return replace(model, name=f'{model.name}_dispersed_{digest}',  # the compiled kernels are keyed by the name
                   control_lower=tuple(posing.control_lower), control_upper=tuple(posing.control_upper),
                   parameters={**model.parameters, 'dispersed_constants': dict(constants)}, control_guess=guess,
                   **functions)


def dispersed_problem(*, problem: Problem, errors: LandingErrors) -> Problem:
    """``problem`` flown by the vehicle of ``errors`` (``dispersed_model``): the same objective, tolerances and
    solver settings."""
    return replace(problem, model=dispersed_model(model=problem.model, errors=errors))


@dataclass(frozen=True, kw_only=True)
class DispersedOptimum:
    """The optimum of one draw's vehicle: its problem, the draw, the solution and whether it passed the solver's
    acceptance; ``dense`` (times [s], rows of x [SI] and λ, ∫L dt as a landing's cost is taken) when it did."""

    problem: Problem
    errors: LandingErrors
    solution: OptimalSolution
    accepted: bool
    dense: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    cost_factor: float = 1.0  # a landing's cost per unit of the posed problem's (``VehiclePosing``)

    @property
    def cost(self) -> float:
        """The optimal cost as a landing's cost is taken (QUAD-TOC: the landing time [s]); NaN when not
        accepted."""
        return self.cost_factor * float(self.solution.cost) if self.accepted else math.nan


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
    factor = vehicle_posing(model=problem.model, errors=errors).cost_factor
    solver = IndirectSolver(problem=vehicle)
    solution = solver.solve(initial_state=np.asarray(initial_state, dtype=float), previous=nominal)
    accepted = solver.criteria.rejects(solution) is None
    dense = None
    if accepted:
        times, rows, cost = solver.dense_trajectory(solution)
        dense = (times, rows, factor * cost)
    return DispersedOptimum(problem=vehicle, errors=errors, solution=solution, accepted=accepted, dense=dense,
                            cost_factor=factor)
