"""Online re-solving (lander_guidance.baselines.mpc): it re-plans at its period, holds the plan between, and lands."""
import numpy as np

from lander_guidance.baselines.mpc import MpcGuidance
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem

QUAD_QC = get_problem('quad-qc')


def test_mpc_lands_the_nominal_case_re_planning_at_its_period():
    x0 = QUAD_QC.default_initial_state
    optimal = IndirectSolver(problem=QUAD_QC).solve(initial_state=x0)
    mpc = MpcGuidance(problem=QUAD_QC, initial_solution=optimal, replan_period_s=0.5)
    run = fly(problem=QUAD_QC, policy=mpc, initial_state=x0)
    assert run.end_reason == 'target' and any(QUAD_QC.in_success_region(x) for x in run.states)
    # re-plans at 0.5, 1.0, ... s while more than two periods (1 s) of the current plan remain (t_f = 2.79 s)
    assert 2 <= len(mpc.solve_times_s) <= 4 and mpc.failed_replans == 0


def test_between_re_plans_the_plan_is_flown_open_loop():
    """With no re-plan due, the controls are the extremal's own samples whatever state it is shown."""
    x0 = QUAD_QC.default_initial_state
    optimal = IndirectSolver(problem=QUAD_QC).solve(initial_state=x0)
    mpc = MpcGuidance(problem=QUAD_QC, initial_solution=optimal, replan_period_s=100.0)
    shown = np.zeros(5)  # not the state: the plan does not look at it
    controls = np.array([mpc(shown) for _ in range(5)])
    times = np.arange(5) * 0.01
    expected = np.column_stack([np.interp(times, optimal.times, optimal.controls[:, j]) for j in range(2)])
    np.testing.assert_array_equal(controls, expected)
    assert mpc.solve_times_s == []
