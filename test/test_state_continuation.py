"""TVR-MOC from a state of A by continuation in the initial state, from the vertical descent a walk starts from.

The state is the first of ``lander evaluate``'s uniform draws in A (seed 0). Its cold start (direct
transcription, then the bang-bang multiple shooting) is rejected; the continuation reaches it, its structure
changing on the way from coast-burn to burn-singular-burn. References: the solver's acceptance criteria,
the minimum principle along every arc (checked inside ``ArcShooting``), an independent DOP853
re-integration of the arcs, and a direct Hermite-Simpson transcription, whose cost the extremal may not
beat by more than 1e-4 (the table's gaps are below 3e-7) nor trail by more.
"""
import numpy as np
import pytest

from lander_guidance.optimal.direct import solve_direct
from lander_guidance.optimal.singular import LOWER, SINGULAR, UPPER, ArcShooting, bang_bang_arcs, structure_births
from lander_guidance.optimal.solution import OptimalSolution
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.state_continuation import (StateContinuationResult, continue_in_state,
                                                        nearest_extremals, walk_start_of)
from lander_guidance.optimal.verify import arc_reference_check
from lander_sim.problems import get_problem

PROBLEM = get_problem('tvr-moc')
UNIFORM_A = np.array([2.739233746429086, 904.6800706458055, -0.4590264760638053, -39.338894578858834,
                      0.0006265404784005447, 8.255111545554435e-05, 10426.54310306872])


@pytest.fixture(scope='module')
def solver():
    return IndirectSolver(problem=PROBLEM)


@pytest.fixture(scope='module')
def continued(solver):
    return continue_in_state(solver=solver, target_state=UNIFORM_A)


def test_the_walk_start_is_the_vertical_descent_at_the_same_altitude_speed_and_mass():
    start = walk_start_of(problem=PROBLEM, state=UNIFORM_A)
    names = PROBLEM.model.state_names
    for name in ('x', 'vx', 'theta', 'omega'):
        assert start[names.index(name)] == 0.0
    for name in ('z', 'vz', 'm'):
        assert start[names.index(name)] == UNIFORM_A[names.index(name)]


def test_the_cold_start_fails_and_the_continuation_solves(solver, continued):
    cold = solver.solve(initial_state=UNIFORM_A, homotopy=False)
    assert solver.criteria.rejects(cold) is not None
    assert continued.solution is not None, (continued.message, continued.last_failures)
    assert solver.criteria.rejects(continued.solution) is None
    np.testing.assert_allclose(continued.solution.initial_state, UNIFORM_A, rtol=0, atol=0)
    structures = [structure for _, structure in continued.structures]
    assert structures[0] == (LOWER, UPPER)  # the vertical descent coasts, then burns
    assert SINGULAR in structures[-1]
    assert continued.reached == 1.0


def test_the_extremal_passes_an_independent_reintegration_and_the_direct_method(continued):
    solution = continued.solution
    check = arc_reference_check(problem=PROBLEM, solution=solution)
    assert check.final_state_error < 1e-6
    assert check.max_abs_hamiltonian < 1e-6
    assert check.transversality_error < 1e-6
    direct = solve_direct(problem=PROBLEM, initial_state=UNIFORM_A, intervals=300,
                          trajectory_guess=(solution.times, solution.states, solution.controls, solution.final_time))
    assert direct.success
    assert -1e-4 < (solution.cost - direct.cost) / direct.cost < 1e-4


def test_the_solver_falls_back_to_the_continuation_outside_the_walk_start(solver):
    assert solver.state_continuation
    assert not IndirectSolver(problem=PROBLEM, arc_structures=False).state_continuation
    assert not IndirectSolver(problem=get_problem('ssc-moc')).state_continuation  # its walks start anywhere in A


def test_births_keep_the_costate_and_the_flight_time():
    costate = np.arange(7.0)
    unknowns = np.concatenate((costate, [2.0, 1.5]))
    births = dict(structure_births(structure=(LOWER, UPPER), unknowns=unknowns, n_state=7))
    # a burn born at t = 0; the coast turning singular (from a short burn, or half-way); the burn turning singular
    assert set(births) == {(UPPER, LOWER, UPPER), (UPPER, SINGULAR, UPPER), (LOWER, SINGULAR, UPPER),
                           (LOWER, UPPER, SINGULAR)}
    for structure, z in births.items():
        np.testing.assert_array_equal(z[:7], costate)
        assert z[7:].sum() == pytest.approx(3.5, rel=1e-14)
        assert np.all(z[7:] > 0.0)
        ArcShooting(problem=PROBLEM, structure=structure)  # each is a structure the shooting accepts
    after_singular = dict(structure_births(structure=(UPPER, SINGULAR, UPPER), unknowns=np.concatenate(
        (costate, [0.1, 2.0, 1.0])), n_state=7))
    assert (UPPER, SINGULAR, LOWER, UPPER) in after_singular


def test_the_structure_read_off_a_bang_bang_extremal_is_its_thrust(solver):
    start = solver.solve(initial_state=walk_start_of(problem=PROBLEM, state=UNIFORM_A), homotopy=False)
    assert solver.criteria.rejects(start) is None
    times, rows, _ = solver.dense_trajectory(start)
    structure, durations = bang_bang_arcs(model=PROBLEM.model, times_s=times, rows=rows)
    assert structure == (LOWER, UPPER)
    assert durations.sum() * PROBLEM.model.time_scale_s == pytest.approx(start.final_time, rel=1e-12)
    switch = durations[0] * PROBLEM.model.time_scale_s
    thrust = solver.shooting.dense_controls(rows)[:, 0]
    step = times[1] - times[0]
    assert np.all(thrust[times < switch - step] == 0.0)
    assert np.all(thrust[times > switch + step] == 1.0)


class _RecordingSolver:
    """Stands in for the solver: records each initial state and rejects it (no solve is needed to see the draws)."""

    def __init__(self, problem):
        self.problem = problem
        self.states = []
        self.criteria = self

    def solve(self, *, initial_state, **_):
        self.states.append(np.asarray(initial_state, dtype=float))
        return initial_state

    def rejects(self, _solution):
        return 'recorded only'


def test_verify_draws_uniform_states_in_all_of_a_on_request():
    from lander_guidance.optimal.quality import attempt_solves

    recorder = _RecordingSolver(PROBLEM)
    accepted, rejected = attempt_solves(solver=recorder, n=50, rng=np.random.default_rng(0), states='uniform')
    assert (len(accepted), rejected) == (0, 50)
    states = np.array(recorder.states)
    lower, upper = PROBLEM.model.initial_area_lower, PROBLEM.model.initial_area_upper
    assert np.all((states >= lower) & (states <= upper))
    theta = PROBLEM.model.state_names.index('theta')
    assert np.all(states[:, theta] != 0.0)  # not the vertical descents the walks start from
    with pytest.raises(ValueError, match='one of auto, uniform, walks'):
        attempt_solves(solver=recorder, n=1, rng=np.random.default_rng(0), states='everywhere')


def test_a_stored_extremal_is_a_start_for_a_neighbouring_state(solver, continued):
    """From the extremal at UNIFORM_A to a state 0.1 of A's width away in x and vx (outside the walk start):
    the continuation from the stored extremal reaches it and passes the solver's acceptance criteria."""
    names = PROBLEM.model.state_names
    neighbour = UNIFORM_A.copy()
    neighbour[names.index('x')] -= 2.0  # m: 0.1 of A's 20 m
    neighbour[names.index('vx')] += 0.1  # m/s: 0.1 of A's 1 m/s
    result = continue_in_state(solver=solver, target_state=neighbour, start=continued.solution)
    assert result.solution is not None, (result.message, result.last_failures)
    assert solver.criteria.rejects(result.solution) is None
    np.testing.assert_allclose(result.solution.initial_state, neighbour, rtol=0, atol=0)


def _extremal_at(state):
    return OptimalSolution(problem=PROBLEM.name, converged=True, message='converged',
                           initial_state=np.asarray(state, dtype=float), final_time=1.0,
                           nodes=np.zeros((1, 14)), iterations=0, alpha=1.0)


def test_the_nearest_stored_extremals_are_nearest_in_the_widths_of_a():
    # 1 m in x is 1/20 of A's width, 1 m/s in vz 1/40, 1e-4 rad in theta 1/20: x and theta tie, vz is nearest
    steps = {'x': 1.0, 'vz': 1.0, 'theta': 1e-4}
    names = PROBLEM.model.state_names
    archive = []
    for name, step in steps.items():
        state = UNIFORM_A.copy()
        state[names.index(name)] += step
        archive.append(_extremal_at(state))
    nearest = nearest_extremals(problem=PROBLEM, archive=archive, state=UNIFORM_A, count=2)
    assert [id(extremal) for extremal in nearest] == [id(archive[1]), id(archive[0])]
    assert nearest_extremals(problem=PROBLEM, archive=archive, state=UNIFORM_A, count=0) == []
    assert nearest_extremals(problem=PROBLEM, archive=[], state=UNIFORM_A, count=3) == []


def test_the_solver_retries_from_a_stored_extremal_and_keeps_what_it_finds(monkeypatch):
    """The path from the walk start stops; the one from the nearest stored extremal is taken next, and its
    result is stored, the archive keeping its newest ``archive_size`` extremals."""
    from lander_guidance.optimal import state_continuation

    solver = IndirectSolver(problem=PROBLEM, archive_size=2)
    stored = [_extremal_at(UNIFORM_A + k) for k in (3.0, 1.0)]
    solver.extremal_archive.extend(stored)
    starts = []
    found = _extremal_at(UNIFORM_A)
    found.final_state_error = found.max_state_defect = found.max_costate_defect = 0.0
    found.max_abs_hamiltonian = found.transversality_error = 0.0

    def fake_continuation(*, solver, target_state, start, settings):
        starts.append(start)
        return StateContinuationResult(solution=None if start is None else found, reached=1.0)

    monkeypatch.setattr(state_continuation, 'continue_in_state', fake_continuation)
    assert solver.solve_by_state_continuation(UNIFORM_A) is found
    assert [id(start) for start in starts] == [id(None), id(stored[1])]  # the walk start, then the nearer one
    assert [id(extremal) for extremal in solver.extremal_archive] == [id(stored[1]), id(found)]
