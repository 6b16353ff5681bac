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
    """With no re-plan due, the controls are the extremal's own, u*(x, λ) along its integration grid (the
    solver's dense trajectory), whatever state it is shown."""
    x0 = QUAD_QC.default_initial_state
    solver = IndirectSolver(problem=QUAD_QC)
    optimal = solver.solve(initial_state=x0)
    mpc = MpcGuidance(problem=QUAD_QC, initial_solution=optimal, replan_period_s=100.0)
    shown = np.zeros(5)  # not the state: the plan does not look at it
    controls = np.array([mpc(shown) for _ in range(5)])
    times = np.arange(5) * 0.01
    dense_times, rows, _ = solver.dense_trajectory(optimal)
    along = solver.shooting.dense_controls(rows)
    expected = np.column_stack([np.interp(times, dense_times, along[:, j]) for j in range(2)])
    np.testing.assert_array_equal(controls, expected)
    assert mpc.solve_times_s == []


def test_the_ssc_moc_case_that_crashed_now_lands():
    """SSC-MOC, `lander robustness --seed 0` state 5, undispersed: the re-plan at 40 s, just after the burn began,
    failed from its warm start (the open-loop plan, its 100 control samples interpolated, had smeared the
    coast-to-burn switch over 0.27 s, and the landing from there lasts 5 s longer than the plan's tail), and the old
    policy flew its stale plan on to its end and then the hover control into a crash. Flying u* along the plan's
    dense trajectory, re-planned warm from the plan's tail and then cold, it lands."""
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states

    problem = get_problem('ssc-moc')
    x0 = draw_initial_states(problem_name='ssc-moc', n=10, seed=0)[5]
    solver = IndirectSolver(problem=problem)
    optimal = solver.solve(initial_state=x0)
    assert solver.criteria.rejects(optimal) is None
    mpc = MpcGuidance(problem=problem, initial_solution=optimal)
    run = fly(problem=problem, policy=mpc, initial_state=x0)
    evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.controls,
                                  optimal=optimal, optimal_dense=solver.dense_trajectory(optimal))
    assert run.end_reason == 'target' and evaluation.success
    assert mpc.failed_replans == 0 and mpc.cold_replans >= 1
    # ZEM/ZEV only after the last plan's end (no re-plan in its last two periods, 10 s): that plan, flown
    # open-loop, ends short of the success region, and the feedback law finishes the landing
    last_plan_end_tick = mpc.plan_start_tick + mpc.plan.final_time * 100.0
    assert len(run.controls) - mpc.fallback_ticks >= last_plan_end_tick - 1
    # measured 4.3 % above the optimum: the cold re-plan at 40 s is a 2 s longer landing than the optimum's tail
    assert evaluation.optimality_error < 0.06


def test_a_failed_re_plan_is_logged_and_the_landing_goes_on_by_zem_zev(caplog):
    """Every re-plan after the first raises: each is counted and logged, never raised, and from the first failure
    on the policy flies ZEM/ZEV, which lands (the SSC-MOC default state)."""
    import logging

    from lander_guidance.baselines.zem_zev import ZemZevPolicy

    problem = get_problem('ssc-moc')
    x0 = problem.default_initial_state
    optimal = IndirectSolver(problem=problem).solve(initial_state=x0)
    mpc = MpcGuidance(problem=problem, initial_solution=optimal)

    def broken(**_):
        raise FloatingPointError('a solver that breaks')

    mpc.solver.solve = broken
    with caplog.at_level(logging.WARNING, logger='lander_guidance.baselines.mpc'):
        run = fly(problem=problem, policy=mpc, initial_state=x0)
    assert run.end_reason == 'target'
    assert mpc.failed_replans >= 1 and mpc.failed_replans == len(mpc.solve_times_s)
    failures = [r for r in caplog.records if 'failed (FloatingPointError: a solver that breaks)' in r.getMessage()]
    assert len(failures) == mpc.failed_replans
    first_failure = mpc.replan_ticks  # the first re-plan is due at one period
    zem_zev = ZemZevPolicy(problem=problem)
    for k in (first_failure, first_failure + 1, len(run.controls) - 1):  # after it, the controls are ZEM/ZEV's
        np.testing.assert_array_equal(run.controls[k], problem.model.clip_control(zem_zev(run.states[k])))
    assert mpc.fallback_ticks == len(run.controls) - first_failure


def test_a_quad_toc_re_plan_inside_a_singular_arc_flies_the_regularised_plan():
    """QUAD-TOC, `lander robustness --seed 0` state 0, undispersed. The re-plan at 1.0 s falls inside the plan's
    singular u2 arc ('singular/upper' then a short 'lower/upper'): no variant of the tail's structure starts with
    a bang arc, which the arc shooting needs, and the old filter let 'singular/upper' through, so the re-plan raised
    and MPC flew ZEM/ZEV from there (the old figures: 23 % above the optimum undispersed). Now the warm arc solve
    finds no structure (None, no error) and MPC flies the regularised extremal, warm from the plan's tail."""
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.optimal.solution import tail_solution

    problem = get_problem('quad-toc')
    x0 = draw_initial_states(problem_name='quad-toc', n=20, seed=0)[0]
    solver = IndirectSolver(problem=problem)
    optimal = solver.solve(initial_state=x0)
    assert solver.criteria.rejects(optimal) is None
    dense = solver.dense_trajectory(optimal)
    singular = next(arc for arc in optimal.arcs if arc.mode.startswith('singular'))
    index = int(np.searchsorted(dense[0], 0.5 * (singular.start_s + singular.end_s)))
    tail = tail_solution(problem=problem, solution=optimal, dense=dense, index=index)
    assert tail.arcs[0].mode == 'singular/upper'
    assert solver.warm_arcs(tail, tail.initial_state) is None  # before: ValueError (structure not singular first)

    mpc = MpcGuidance(problem=problem, initial_solution=optimal)
    run = fly(problem=problem, policy=mpc, initial_state=x0)
    evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.controls,
                                  optimal=optimal, optimal_dense=dense)
    assert run.end_reason == 'target' and evaluation.success
    assert mpc.failed_replans == 0 and mpc.replan_kinds['regularised warm'] >= 1
    assert sum(mpc.replan_kinds.values()) == len(mpc.solve_times_s) == len(mpc.replan_log)
    inside = [why for _, kind, why in mpc.replan_log if kind.startswith('regularised') and why is not None
              and 'starts with a bang arc' in why]
    assert inside, mpc.replan_log
    # measured 0.008 % above the time optimum (the control held at its mean over each period; 23 % before). The
    # bound: the regularised extremal lands 0.45-1.64 % later than the time optimum over a whole landing, and it
    # flies only the last 0.6 s of this 1.64 s one
    assert evaluation.optimality_error < 0.01


def test_the_hold_is_the_plans_mean_over_each_control_period():
    """hold='mean': each control is the mean of the plan's dense control over the coming period (trapezoids);
    'sample' (QUAD-QC's default) the value at its start; an unknown hold is refused."""
    import pytest

    x0 = QUAD_QC.default_initial_state
    solver = IndirectSolver(problem=QUAD_QC)
    optimal = solver.solve(initial_state=x0)
    mpc = MpcGuidance(problem=QUAD_QC, initial_solution=optimal, replan_period_s=100.0, hold='mean')
    controls = np.array([mpc(np.zeros(5)) for _ in range(3)])
    dense = solver.dense_trajectory(optimal)
    along = solver.dense_controls(optimal, dense)
    for k in range(3):
        fine = np.linspace(0.01 * k, 0.01 * (k + 1), 2001)
        mean = [np.mean(np.interp(fine, dense[0], along[:, j])) for j in range(2)]
        np.testing.assert_allclose(controls[k], mean, atol=1e-6)  # the fine grid's own quadrature error
    assert MpcGuidance(problem=QUAD_QC, initial_solution=optimal).hold == 'sample'
    with pytest.raises(ValueError, match='unknown control hold'):
        MpcGuidance(problem=QUAD_QC, initial_solution=optimal, hold='ramp')


def test_the_robustness_records_count_each_landings_re_plans_by_kind():
    """A flight's record carries MPC's re-plans by kind and its log; a law without re-plans none; a level's
    figures sum the kinds over its landings."""
    from types import SimpleNamespace

    from lander_guidance.evaluation.robustness import replan_record, summarise_law

    assert replan_record(lambda x: x) == {}
    mpc = SimpleNamespace(replan_kinds={'warm': 2, 'regularised warm': 1, 'failed': 0},
                          replan_log=[(25, 'warm', None), (50, 'warm', None), (75, 'regularised warm', 'why')])
    record = replan_record(mpc)
    assert record == {'replans': {'warm': 2, 'regularised warm': 1, 'failed': 0},
                      'replan_log': [[25, 'warm', None], [50, 'warm', None], [75, 'regularised warm', 'why']]}
    flight = {'success': True, 'optimality_error': 0.0, 'step_time_median_s': 1e-4, 'step_time_max_s': 1e-3,
              'guidance_s': 0.1, 'end_reason': 'target'}
    figures = summarise_law([{**flight, **record}, {**flight, 'replans': {'warm': 1, 'failed': 1}}])
    assert figures['replans'] == {'warm': 3, 'regularised warm': 1, 'failed': 1}
    assert 'replans' not in summarise_law([flight])
