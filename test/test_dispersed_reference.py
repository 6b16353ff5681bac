"""The optimum of a dispersed vehicle (``optimal.dispersed``): the vehicle it poses is the one the dispersed plant
flies (QUAD, SSC), with no errors it is the nominal problem, a weaker QUAD thrust lands later and a stronger one
sooner, a lower SSC exhaust speed burns more, and ``lander robustness --dispersed-reference`` measures each flight
against it."""
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from lander_guidance.evaluation.robustness import NOMINAL_ERRORS, fly_state
from lander_guidance.optimal.dispersed import dispersed_model, dispersed_optimum, dispersed_problem
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.learning.policy import default_model_dir
from lander_sim.dispersions import (DispersedPlant, DispersionSet, LandingErrors, default_dispersions, landing_errors,
                                    landing_seed)
from lander_sim.integrator import Propagator
from lander_sim.problems import get_problem

QUAD_TOC = get_problem('quad-toc')
X0 = np.array([-2.0, 10.0, 0.4, -0.6, 0.1])  # a QUAD state in A, off its mirror symmetry (x = vx = θ = 0)
SSC_MOC = get_problem('ssc-moc')
SSC_X0 = np.array([100.0, 1500.0, -5.0, -20.0, 10000.0])  # an SSC state in A (SI: m, m/s, kg)


def _errors(**changes) -> LandingErrors:
    return replace(NOMINAL_ERRORS, **changes)


@pytest.mark.parametrize('nominal', [QUAD_TOC.model, SSC_MOC.model], ids=lambda model: model.name)
def test_with_no_errors_the_dispersed_vehicle_is_the_nominal_one_bit_for_bit(nominal):
    copy = dispersed_model(model=nominal, errors=NOMINAL_ERRORS)
    assert copy.name != nominal.name  # its compiled kernels are its own
    assert (copy.control_lower, copy.control_upper) == (nominal.control_lower, nominal.control_upper)
    n = nominal.n_state
    sizes = {'rhs_with_control': 2 * n, 'augmented_rhs': 2 * n, 'switching_functions': nominal.n_switching,
             'optimal_control': nominal.n_control}
    rng = np.random.default_rng(0)
    for _ in range(50):
        y, u = rng.normal(size=2 * n), rng.uniform(0.0, 1.0, size=2)
        y[n - 1] = abs(y[n - 1]) + 0.5  # SSC: a mass > 0; QUAD: any pitch
        for alpha in (0.0, 0.5, 1.0):
            for name, size in sizes.items():
                args = (y, u, alpha) if name == 'rhs_with_control' else (y, alpha)
                out_a, out_b = np.empty(size), np.empty(size)
                getattr(nominal, name)(*args, out_a)
                getattr(copy, name)(*args, out_b)
                assert np.array_equal(out_a, out_b), name
            assert nominal.hamiltonian(y, u, alpha) == copy.hamiltonian(y, u, alpha)
            assert nominal.running_cost(u, alpha) == copy.running_cost(u, alpha)


def _plant_and_vehicle(*, problem, dispersions, index, initial_state):
    """Landing ``index`` (seed 0) flown by the plant, its draw, its posed vehicle and one control period of it."""
    seed = landing_seed(0, index)
    errors = landing_errors(dispersions=dispersions, model=problem.model, seed=seed)
    vehicle = dispersed_model(model=problem.model, errors=errors)
    plant = DispersedPlant(problem=problem, dispersions=dispersions, seed=seed, initial_state=initial_state,
                           control_rate_hz=100.0, physics_dt_s=0.001)
    return plant, errors, vehicle, Propagator(model=vehicle, duration=0.01, physics_dt=0.001)


def test_the_dispersed_vehicle_is_the_one_the_dispersed_plant_flies():
    # a plant with only the constant errors (no noise, latency or delay): one period of each command is the
    # dispersed model's RK4 under the control the actuators apply, to rounding; its bounds are the applied ones
    dispersions = DispersionSet(thrust_scale_sigma=0.02, mass_sigma=0.02, steering_scale_sigma=0.01,
                                steering_bias_sigma=0.01, gravity_sigma=0.001)
    plant, _, vehicle, step = _plant_and_vehicle(problem=QUAD_TOC, dispersions=dispersions, index=4, initial_state=X0)
    lower, upper = plant.applied(np.array(QUAD_TOC.model.control_lower)), plant.applied(
        np.array(QUAD_TOC.model.control_upper))
    np.testing.assert_allclose(vehicle.control_lower, lower, rtol=0, atol=1e-15)
    np.testing.assert_allclose(vehicle.control_upper, upper, rtol=0, atol=1e-15)
    x = X0.copy()
    for command in ([1.0, 1.0], [0.05, -1.0], [0.6, 0.3], [1.0, -0.2]):
        expected = step(x, plant.applied(np.array(command)))
        x = plant.advance(np.array(command))
        np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-12)


def test_with_no_dispersions_the_dispersed_optimum_is_the_nominal_one():
    # the nominal optimum comes from the project's solver on the nominal model, the other from the same solver on
    # the dispersed model of a zero draw: the same extremal to the acceptance tolerances (1e-6)
    nominal = IndirectSolver(problem=QUAD_TOC).solve(initial_state=X0)
    optimum = dispersed_optimum(problem=QUAD_TOC, dispersions=DispersionSet(name='none'), seed=landing_seed(0, 0),
                                initial_state=X0)  # cold: no warm start to lean on
    assert optimum.accepted and optimum.errors == NOMINAL_ERRORS
    assert optimum.cost == pytest.approx(nominal.cost, abs=1e-6)
    assert optimum.solution.final_time == pytest.approx(nominal.final_time, abs=1e-6)


def test_a_weaker_thrust_lands_later_and_a_stronger_one_sooner_on_an_extremal():
    # QUAD-TOC's cost is its landing time: with 3 % less thrust acceleration no control lands as soon as the
    # nominal optimum (every admissible control of the weak vehicle is one of the nominal vehicle's, scaled down),
    # with 3 % more it lands sooner; both solves pass the acceptance (|H| <= 1e-6 along the extremal, as H ≡ 0 at
    # a free final time, and the final-state error <= 1e-6)
    solver = IndirectSolver(problem=QUAD_TOC)
    nominal = solver.solve(initial_state=X0)
    for factor in (0.97, 1.03):
        vehicle = dispersed_problem(problem=QUAD_TOC, errors=_errors(thrust_scale=factor))
        weak = IndirectSolver(problem=vehicle)
        solution = weak.solve(initial_state=X0, previous=nominal)
        assert weak.criteria.rejects(solution) is None
        assert solution.max_abs_hamiltonian <= 1e-6
        assert (solution.final_time > nominal.final_time + 1e-3) == (factor < 1.0)
        assert (solution.final_time < nominal.final_time - 1e-3) == (factor > 1.0)


def test_bad_draws_and_models_are_refused_clearly():
    with pytest.raises(ValueError, match='thrust_scale must be > 0'):
        dispersed_model(model=QUAD_TOC.model, errors=_errors(thrust_scale=0.0))
    with pytest.raises(ValueError, match='no pitch rate of both signs'):
        dispersed_model(model=QUAD_TOC.model, errors=_errors(steering_bias=1.5))
    with pytest.raises(ValueError, match='must be finite'):
        dispersed_model(model=QUAD_TOC.model, errors=_errors(gravity_ratio=math.nan))
    with pytest.raises(ValueError, match="model 'tvr' is not posed"):
        dispersed_model(model=get_problem('tvr-moc').model, errors=NOMINAL_ERRORS)
    result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'robustness', '--problem', 'rwsc-moc',
                             '--n', '1', '--dispersed-reference'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "model 'rwsc' is not posed" in result.stderr
    assert 'Traceback' not in result.stderr


def test_robustness_records_the_excess_over_the_dispersed_optimum():
    # one state, the DNN at ×0 and ×1: at ×0 the dispersed optimum is the nominal one (the same excess); at ×1
    # the flight is measured against its own draw's optimum (that optimum's cost is not the nominal one)
    dispersions = default_dispersions(QUAD_TOC)
    records = fly_state(problem_name='quad-toc', model_dir=str(default_model_dir('quad-toc')), initial_state=X0,
                        index=0, seed=0, dispersions=dispersions, levels=(0.0, 1.0), laws=('dnn',),
                        compensate_delay=True, dispersed_reference=True)
    undispersed, dispersed = records
    assert undispersed['optimality_error_dispersed'] == undispersed['optimality_error']
    assert undispersed['landing_errors'] == NOMINAL_ERRORS.as_dict()
    assert dispersed['dispersed_optimal_solved'] and dispersed['success']
    # QUAD-TOC's cost is its landing time: both optima land within 1.4-3.6 s (QUAD_LIMITS), and differ
    assert 1.0 < undispersed['dispersed_optimal_cost'] < 4.0 and 1.0 < dispersed['dispersed_optimal_cost'] < 4.0
    assert dispersed['dispersed_optimal_cost'] != undispersed['dispersed_optimal_cost']
    assert dispersed['landing_errors'] == landing_errors(dispersions=dispersions, model=QUAD_TOC.model,
                                                         seed=landing_seed(0, 0)).as_dict()
    # the same flight cost against two optima: (1 + e) times the optimum to the same distance is the cost
    assert dispersed['optimality_error_dispersed'] != dispersed['optimality_error']
    json.dumps(dispersed)  # a record is JSON
    plain = fly_state(problem_name='quad-toc', model_dir=str(default_model_dir('quad-toc')), initial_state=X0,
                      index=0, seed=0, dispersions=dispersions, levels=(1.0,), laws=('dnn',), compensate_delay=True)
    assert 'optimality_error_dispersed' not in plain[0]  # off by default: the records of before
    assert plain[0]['optimality_error'] == dispersed['optimality_error']



def test_the_dispersed_lander_is_the_one_the_dispersed_plant_flies_and_its_cost_is_a_landings():
    # SSC with thrust, Isp and gravity errors (its steering errors turn the direction, which the optimum chooses
    # freely, and its mass error is the navigation's): one period of each command is the posed model's RK4 of the
    # command itself, to rounding; the posed running cost times 1 + ε_Isp is the landing's (nominal c2, applied u1)
    dispersions = DispersionSet(thrust_scale_sigma=0.01, isp_sigma=0.01, gravity_sigma=0.001)
    plant, errors, vehicle, step = _plant_and_vehicle(problem=SSC_MOC, dispersions=dispersions, index=2,
                                                      initial_state=SSC_X0)
    x = SSC_X0.copy()
    for command in ([1.0, 0.3], [0.0, -0.2], [0.6, 0.05]):
        expected = step(x, np.array(command))
        x = plant.advance(np.array(command))
        np.testing.assert_allclose(x, expected, rtol=1e-12, atol=1e-9)
        for alpha in (0.0, 1.0):
            landing = SSC_MOC.model.running_cost(plant.last_applied, alpha)
            posed = vehicle.running_cost(np.array(command), alpha)
            assert errors.isp_ratio * posed == pytest.approx(landing, rel=1e-12)


def test_a_weaker_lander_engine_spends_more_propellant_on_an_extremal():
    # SSC-MOC: the same vehicle with 2 % less exhaust speed burns 1/0.98 of the propellant of any given landing
    # per unit of thrust, so the optimum costs more (both solves pass the acceptance, |H| <= 1e-6)
    solver = IndirectSolver(problem=SSC_MOC)
    nominal = solver.solve(initial_state=SSC_X0)
    assert solver.criteria.rejects(nominal) is None
    vehicle = dispersed_problem(problem=SSC_MOC, errors=_errors(isp_ratio=0.98))
    weak = IndirectSolver(problem=vehicle)
    solution = weak.solve(initial_state=SSC_X0, previous=nominal)
    assert weak.criteria.rejects(solution) is None
    assert solution.cost > nominal.cost * 1.001
