"""Lossless convexification of SSC-MOC (lander_guidance.baselines.convex): the SOCP's fuel against the indirect
optimum, the relaxation's tightness, and the guidance flown in the loop."""
import numpy as np
import pytest

from lander_guidance.baselines.convex import ConvexGuidance, ConvexLanding
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.models.moon import C1, C1_N, C2, C2_M_S
from lander_sim.problems import get_problem

SSC_MOC = get_problem('ssc-moc')
# the SSC-MOC cost is ∫ (c1/c2) u1 dt in the model's constants; the propellant is ∫ (c1_N/c2_m_s) u1 dt [kg]
FUEL_KG_PER_COST = (C1_N / C2_M_S) / (C1 / C2)


def test_the_convex_fuel_agrees_with_the_indirect_optimum_within_one_percent():
    x0 = SSC_MOC.default_initial_state
    optimal = IndirectSolver(problem=SSC_MOC).solve(initial_state=x0)
    assert optimal.converged, optimal.message
    plan = ConvexLanding(problem=SSC_MOC, intervals=60).solve(initial_state=x0)
    assert plan is not None
    indirect_fuel = optimal.cost * FUEL_KG_PER_COST
    assert plan.fuel_kg == pytest.approx(indirect_fuel, rel=0.01)
    assert plan.fuel_kg >= indirect_fuel * (1.0 - 1e-3)  # a feasible plan cannot beat the optimum (to discretisation)
    assert plan.final_time == pytest.approx(optimal.final_time, rel=0.02)
    assert plan.slack_gap <= 1e-6  # lossless: |a| = σ wherever it thrusts
    assert np.all(np.linalg.norm(plan.acceleration, axis=1) * plan.mass[:-1] <= C1_N * (1.0 + 1e-6))


def test_an_impossible_final_time_is_infeasible_not_a_wrong_plan():
    landing = ConvexLanding(problem=SSC_MOC, intervals=20)
    assert landing.solve_fixed_time(initial_state=SSC_MOC.default_initial_state, final_time=5.0) is None


def test_convex_guidance_lands_the_nominal_case():
    run = fly(problem=SSC_MOC, policy=ConvexGuidance(problem=SSC_MOC, replan_period_s=5.0),
              initial_state=SSC_MOC.default_initial_state)
    assert run.end_reason == 'target'
    assert any(SSC_MOC.in_success_region(x) for x in run.states)


def test_the_convex_guidance_refuses_another_model():
    with pytest.raises(ValueError, match='ssc'):
        ConvexLanding(problem=get_problem('rwsc-moc'))
