"""TVR-MOC near a vertical descent: an extremal with a singular thrust arc, shot over its arc structure.

The state is one that the bang-bang multiple shooting, its cold start and the continuation in α all fail to
solve (a warm step of a verification walk, seed 2018). References: the minimum principle along every arc
(σ < 0 on a burn, σ ≡ σ̇ ≡ 0 on the singular arc, Kelley's condition), H ≡ 0 (free final time), the target
and λ_m(t_f) = 0, an independent DOP853 re-integration of the arcs, and a direct Hermite-Simpson
transcription of the same problem, which shows the same low-thrust arc and a cost the extremal may not
beat by more than the direct method's discretisation error, nor trail by more than 1e-4.
"""
import numpy as np
import pytest

from lander_guidance.optimal.direct import solve_direct
from lander_guidance.optimal.singular import (LOWER, SINGULAR, UPPER, ArcShooting, SingularArcGuess,
                                              guesses_from_direct)
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.verify import reference_check
from lander_sim.models import tvr
from lander_sim.problems import get_problem

PROBLEM = get_problem('tvr-moc')
NEAR_VERTICAL = np.array([0.060846167134747886, 528.225728418002, -0.01905171195212072, -6.92536122624738,
                          -2.677333114498589e-05, 3.2901956791269257e-06, 9922.066630951653])


@pytest.fixture(scope='module')
def solver():
    return IndirectSolver(problem=PROBLEM)


@pytest.fixture(scope='module')
def extremal(solver):
    return solver.solve_by_arcs(NEAR_VERTICAL)


def test_bang_bang_shooting_fails_from_the_cold_guess(solver):
    solution = solver.shooting.solve(initial_state=NEAR_VERTICAL, guess=solver.cold_guess(NEAR_VERTICAL))
    assert solver.criteria.rejects(solution) is not None


def test_the_extremal_burns_coasts_on_low_thrust_and_burns(extremal, solver):
    assert solver.criteria.rejects(extremal) is None, extremal.message
    assert [arc.mode for arc in extremal.arcs] == [UPPER, SINGULAR, UPPER]
    singular = extremal.arcs[1]
    assert singular.end_s - singular.start_s > 0.5 * extremal.final_time
    assert extremal.arcs[0].end_s < 0.1  # a first burn of a fraction of a second [s]
    on_arc = (extremal.times > singular.start_s) & (extremal.times < singular.end_s)
    thrust = extremal.controls[on_arc, 0]
    assert np.all((thrust > 1e-5) & (thrust < 0.05))
    np.testing.assert_allclose(np.abs(extremal.controls[on_arc, 1]), tvr.GIMBAL_MAX, rtol=0, atol=1e-15)
    assert extremal.final_state_error < 1e-6
    assert extremal.max_abs_hamiltonian < 1e-6
    assert extremal.transversality_error < 1e-6


def test_minimum_principle_along_the_singular_arc(extremal):
    shooting = ArcShooting.for_solution(problem=PROBLEM, solution=extremal)
    law = PROBLEM.model.singular_arc
    times, rows, _ = shooting.dense_trajectory(extremal)
    singular = extremal.arcs[1]
    inside = (times > singular.start_s + 1e-6) & (times < singular.end_s - 1e-6)
    model_rows = np.hstack((PROBLEM.model.to_model_units(rows[inside, :7]), rows[inside, 7:]))
    assert max(abs(law.switching(y, 1.0)) for y in model_rows) < 1e-7
    assert max(abs(law.switching_rate(y, 1.0)) for y in model_rows) < 1e-7
    assert max(shooting.kelley_slope(y) for y in model_rows[::50]) < 0.0
    burns = [np.hstack((PROBLEM.model.to_model_units(r[:7]), r[7:])) for t, r in zip(times, rows)
             if t > singular.end_s + 1e-3]
    assert max(law.switching(y, 1.0) for y in burns) < 0.0


def test_dop853_reintegration_and_dense_trajectory_agree(extremal):
    check = reference_check(problem=PROBLEM, solution=extremal)
    assert check.final_state_error < 1e-6
    assert check.max_abs_hamiltonian < 1e-6
    assert check.transversality_error < 1e-6
    times, rows, cumulative = ArcShooting.for_solution(problem=PROBLEM, solution=extremal).dense_trajectory(extremal)
    assert times[-1] == pytest.approx(extremal.final_time, rel=1e-12)
    np.testing.assert_allclose(rows[0, :7], NEAR_VERTICAL, rtol=1e-12)
    assert cumulative[-1] == pytest.approx(extremal.cost, rel=1e-9)


def test_cost_agrees_with_direct_collocation(extremal):
    direct = solve_direct(problem=PROBLEM, initial_state=NEAR_VERTICAL, intervals=300,
                          trajectory_guess=(extremal.times, extremal.states, extremal.controls,
                                            extremal.final_time))
    assert direct.success
    gap = (extremal.cost - direct.cost) / direct.cost
    assert -1e-4 < gap < 1e-4
    low = (direct.times > extremal.arcs[1].start_s + 1.0) & (direct.times < extremal.arcs[1].end_s - 1.0)
    assert np.all(direct.controls[low, 0] < 0.05)  # the direct optimum flies the same low-thrust arc


def test_a_structure_without_the_singular_arc_is_rejected(extremal):
    """Burn-coast-burn converges to a point that is no extremal: σ > 0 (thrust not worth it) on the first
    burn. The minimum-principle check along the arcs catches it."""
    durations = np.array([arc.end_s - arc.start_s for arc in extremal.arcs]) / PROBLEM.model.time_scale_s
    guess = SingularArcGuess(costate=extremal.nodes[0, 7:], durations=durations)
    solution = ArcShooting(problem=PROBLEM, structure=(UPPER, LOWER, UPPER)).solve(initial_state=NEAR_VERTICAL,
                                                                                   guess=guess)
    assert not solution.converged
    assert 'upper arc 0: sigma' in solution.message


@pytest.mark.parametrize('structure', [(SINGULAR, UPPER), (UPPER, UPPER), (UPPER, 'coast'), ()])
def test_arc_shooting_refuses_bad_structures(structure):
    with pytest.raises(ValueError):
        ArcShooting(problem=PROBLEM, structure=structure)


@pytest.mark.parametrize('name', ['tvr-qc', 'ssc-moc'])
def test_arc_shooting_needs_the_bang_bang_problem_of_a_model_with_a_singular_law(name):
    with pytest.raises(ValueError):
        ArcShooting(problem=get_problem(name))


def test_guesses_read_the_arcs_off_a_direct_profile():
    """A first interval of impulse, a stretch of intermediate thrust, then full thrust: burn-singular-burn,
    with a first arc as long as the impulse; a coast then a burn reads as lower-upper."""
    times = np.linspace(0.0, 30.0, 101)  # s: intervals of 0.3 s
    costates = np.zeros((101, 7))
    thrust = np.where(np.arange(101) < 60, 0.002, 1.0)
    thrust[0] = 0.3
    controls = np.column_stack((thrust, np.zeros(101)))
    guesses = guesses_from_direct(problem=PROBLEM, times_s=times, controls=controls, costates=costates)
    structure, guess = guesses[0]
    assert structure == (UPPER, SINGULAR, UPPER)
    interval = 0.3 / PROBLEM.model.time_scale_s  # model time
    assert guess.durations[0] == pytest.approx(0.3 * interval)  # the first node's impulse
    assert guess.durations.sum() == pytest.approx(30.0 / PROBLEM.model.time_scale_s)
    assert (LOWER, UPPER) in [s for s, _ in guesses]  # the bang-bang reading comes too
    coast = np.column_stack((np.where(np.arange(101) < 60, 0.0, 1.0), np.zeros(101)))
    assert guesses_from_direct(problem=PROBLEM, times_s=times, controls=coast, costates=costates)[0][0] == (
        LOWER, UPPER)


def test_switching_times_are_the_junctions(extremal, solver):
    from lander_guidance.optimal.switches import switching_times

    switches = switching_times(shooting=solver.shooting, solution=extremal)
    assert [s.time_s for s in switches] == pytest.approx([extremal.arcs[0].end_s, extremal.arcs[1].end_s])
    assert switches[0].before == 1.0 and 0.0 < switches[0].after < 0.05
    assert 0.0 < switches[1].before < 0.05 and switches[1].after == 1.0


def test_walk_steps_away_solve_warm_from_the_arcs(extremal, solver):
    """From the neighbour's arcs, without any fallback to the bang-bang shooting or a direct solve: a twentieth
    of half a random-walk step (η = 0.02 of A's ranges) keeps burn-singular-burn, with a shorter first burn;
    half a step away the singular arc has vanished (a direct solution there shows no intermediate thrust),
    and the warm start over the arcs finds coast-then-burn among the simpler structures."""
    step = np.array([0.2, -15.0, 0.01, 0.4, 2e-5, -2e-6, 40.0])
    near = solver.solve(initial_state=NEAR_VERTICAL + 0.05 * step, previous=extremal, fallback=False)
    assert solver.criteria.rejects(near) is None, near.message
    assert solver.last_path == 'warm'
    assert [arc.mode for arc in near.arcs] == [UPPER, SINGULAR, UPPER]
    assert near.arcs[0].end_s < extremal.arcs[0].end_s
    far = solver.warm_arcs(extremal, NEAR_VERTICAL + step)
    assert solver.criteria.rejects(far) is None, far.message
    assert [arc.mode for arc in far.arcs] == [LOWER, UPPER]
    direct = solve_direct(problem=PROBLEM, initial_state=NEAR_VERTICAL + step, intervals=300)
    assert direct.success and float(direct.controls[1:-1, 0].min()) < 1e-3
    assert far.cost == pytest.approx(direct.cost, rel=1e-4)


@pytest.mark.parametrize('setting', [True, False])
def test_evaluation_workers_solve_with_the_arc_setting(setting):
    from lander_guidance.evaluation import offline
    from lander_guidance.learning.policy import default_model_dir

    offline._init('tvr-moc', str(default_model_dir('tvr-moc')), 0, setting)
    assert offline._worker['solver'].arc_structures is setting
