"""QUAD-QC by indirect multiple shooting: convergence, Pontryagin conditions, and an independent check.

References: H ≡ 0 along a free-final-time extremal of an autonomous problem; the final state equals the
target; an adaptive DOP853 re-integration of every segment (independent of the solver's RK4) must
reproduce the nodes; the cost agrees with a direct Hermite-Simpson transcription on a finer mesh.
"""
import numpy as np
import pytest

from lander_guidance.optimal.direct import solve_direct
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.verify import reference_check
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-qc')
LOWER = np.array(PROBLEM.model.initial_area_lower)
UPPER = np.array(PROBLEM.model.initial_area_upper)


@pytest.fixture(scope='module')
def solver():
    return IndirectSolver(problem=PROBLEM)


@pytest.fixture(scope='module')
def hundred_solutions(solver):
    rng = np.random.default_rng(2018)
    states = rng.uniform(LOWER, UPPER, size=(100, 5))
    return [solver.solve(initial_state=x0) for x0 in states]


def test_at_least_99_of_100_random_states_converge_with_tight_errors(hundred_solutions, solver):
    accepted = [s for s in hundred_solutions if solver.criteria.rejects(s) is None]
    assert len(accepted) >= 99
    for solution in accepted:
        assert solution.final_state_error < 1e-6
        assert solution.max_state_defect < 1e-6
        # H at the 50 even samples plus t_f (the sample grid has 100 points uniform in time)
        assert solution.max_abs_hamiltonian < 1e-6
        assert solution.states.shape == (100, 5) and solution.controls.shape == (100, 2)
        assert np.all(solution.controls >= np.array(PROBLEM.model.control_lower) - 1e-12)
        assert np.all(solution.controls <= np.array(PROBLEM.model.control_upper) + 1e-12)


def test_independent_integrator_reproduces_the_extremals(hundred_solutions):
    for solution in hundred_solutions[:8]:
        check = reference_check(problem=PROBLEM, solution=solution)
        assert check.final_state_error < 1e-6
        assert check.max_state_defect < 1e-6
        assert check.max_relative_costate_defect < 1e-6
        assert check.max_abs_hamiltonian < 1e-6


def test_cost_agrees_with_direct_transcription_within_half_a_percent(hundred_solutions):
    for solution in hundred_solutions[:5]:
        direct = solve_direct(problem=PROBLEM, initial_state=solution.initial_state, intervals=150)
        assert direct.success
        assert solution.cost == pytest.approx(direct.cost, rel=5e-3)
        assert solution.final_time == pytest.approx(direct.final_time, rel=1e-2)
        # the indirect extremal is the sharper one: it never costs more than the discretised optimum by much
        assert solution.cost <= direct.cost * (1 + 1e-4)


def test_single_shooting_from_the_exact_costate_misses_the_target(hundred_solutions, solver):
    """Why multiple shooting: the attitude saddle amplifies rounding over a full landing (ERRATA.md)."""
    kernels = solver.shooting.kernels
    misses = []
    for solution in hundred_solutions[:10]:
        steps = solver.shooting.config.steps_per_segment * solver.shooting.config.segments
        end = kernels.propagate(solution.nodes[0], solution.final_time, steps, PROBLEM.alpha)
        misses.append(np.abs(end[:5]).max())
    assert max(misses) > 1e-3 > max(s.final_state_error for s in hundred_solutions[:10])


def test_warm_start_from_a_neighbour_converges_quickly(hundred_solutions, solver):
    rng = np.random.default_rng(5)
    previous = hundred_solutions[0]
    for _ in range(10):
        x0 = np.clip(previous.initial_state + rng.uniform(-0.02, 0.02, 5) * (UPPER - LOWER), LOWER, UPPER)
        solution = solver.shooting.solve(initial_state=x0, guess=solver.warm_guess(previous, x0))
        assert solver.criteria.rejects(solution) is None
        assert solution.jacobian_evaluations <= 4 and solution.iterations <= 20
        previous = solution


def test_a_carried_jacobian_gives_the_same_extremal_without_new_jacobians(hundred_solutions, solver):
    """Starting Newton from the neighbour's Jacobian changes the path, not the answer: the same unknowns
    as a fresh start (both converge to the 1e-10 residual tolerance), and no finite-difference Jacobian."""
    rng = np.random.default_rng(7)
    previous = hundred_solutions[1]
    assert previous.jacobian is not None
    jacobians = {'carried': [], 'fresh': []}
    for _ in range(5):
        x0 = np.clip(previous.initial_state + rng.uniform(-0.02, 0.02, 5) * (UPPER - LOWER), LOWER, UPPER)
        guess = solver.warm_guess(previous, x0)
        carried = solver.shooting.solve(initial_state=x0, guess=guess)
        guess.jacobian = None
        fresh = solver.shooting.solve(initial_state=x0, guess=guess)
        assert solver.criteria.rejects(carried) is None and solver.criteria.rejects(fresh) is None
        jacobians['carried'].append(carried.jacobian_evaluations)
        jacobians['fresh'].append(fresh.jacobian_evaluations)
        assert abs(carried.final_time - fresh.final_time) < 1e-8
        np.testing.assert_allclose(carried.nodes, fresh.nodes, atol=1e-7)
        previous = carried
    assert min(jacobians['fresh']) >= 1 and jacobians['carried'].count(0) >= 3
    assert sum(jacobians['carried']) < sum(jacobians['fresh'])


def test_the_tangent_prediction_is_second_order_in_the_walk_step(hundred_solutions, solver):
    """r(z_prev - J⁻¹ ∂r/∂x0 Δx0, x0 + Δx0) = O(|Δx0|²) with the exact Jacobian at the extremal (a first-order
    Taylor step of the implicit function z(x0)): halving the step divides the residual by about 4 (at least
    3 here), and it is far below the first-order residual of the shifted nodes."""
    from dataclasses import replace

    shooting = solver.shooting
    base = hundred_solutions[3]
    x_model = PROBLEM.model.to_model_units(base.initial_state)
    z = shooting.pack(solver.shifted_guess(base, base.initial_state))
    _, exact_jacobian = shooting.residual_and_jacobian(z, x_model)
    previous = replace(base, jacobian=exact_jacobian)
    direction = np.random.default_rng(11).uniform(-1.0, 1.0, 5) * (UPPER - LOWER)

    def residual_norm(guess, x0):
        return np.abs(shooting.residual(shooting.pack(guess), PROBLEM.model.to_model_units(x0))).max()

    predicted, shifted = {}, {}
    for scale in (0.01, 0.005):
        x0 = base.initial_state + scale * direction
        predicted[scale] = residual_norm(shooting.tangent_guess(previous=previous, initial_state=x0), x0)
        shifted[scale] = residual_norm(solver.shifted_guess(previous, x0), x0)
    assert predicted[0.005] < predicted[0.01] / 3.0
    assert 1.5 < shifted[0.01] / shifted[0.005] < 2.5  # first order
    assert predicted[0.01] < 0.1 * shifted[0.01]


def test_a_useless_carried_jacobian_is_replaced(hundred_solutions, solver):
    """A carried Jacobian that points nowhere (here its negative) fails the line search at once; Newton then
    computes a fresh one and converges as from a plain warm start."""
    previous = hundred_solutions[2]
    x0 = previous.initial_state + 0.01 * (UPPER - LOWER)
    guess = solver.warm_guess(previous, x0)
    guess.jacobian = -previous.jacobian
    solution = solver.shooting.solve(initial_state=x0, guess=guess)
    assert solver.criteria.rejects(solution) is None
    assert solution.jacobian_evaluations >= 1


def test_a_failed_warm_start_falls_back_to_a_cold_one_unless_told_not_to(hundred_solutions, solver):
    """A neighbour whose nodes are all zero cannot start Newton (as in the test below): with ``fallback`` the
    cold start solves the state anyway; without it the warm failure is returned, checked and rejected."""
    from dataclasses import replace

    good = hundred_solutions[4]
    useless = replace(good, nodes=np.zeros_like(good.nodes), final_time=0.2 * PROBLEM.model.time_scale_s,
                      jacobian=None)
    x0 = good.initial_state
    alone = solver.solve(initial_state=x0, previous=useless, fallback=False)
    assert solver.last_path == 'warm' and solver.criteria.rejects(alone) is not None
    rescued = solver.solve(initial_state=x0, previous=useless)
    assert solver.last_path == 'cold' and solver.criteria.rejects(rescued) is None
    assert abs(rescued.final_time - good.final_time) < 1e-6


def test_a_non_converged_solve_is_reported_and_rejected(solver):
    from lander_guidance.optimal.shooting import ShootingGuess

    x0 = np.array([1.0, 10.0, 0.0, 0.0, 0.1])
    nodes = np.zeros((solver.shooting.config.segments, 10))
    solution = solver.shooting.solve(initial_state=x0, guess=ShootingGuess(final_time=0.2, nodes=nodes))
    assert not solution.converged
    assert solver.criteria.rejects(solution) is not None
