"""The warm time-optimal walk step (``IndirectSolver.warm_time_optimal``, ``optimal/warm_arcs.py``).

References: hand-written arc lists for the neighbouring structures; for the solver, states 4, 5 and 6 of the
random stream of walk 0 of ``lander generate --problem quad-toc --seed 2018`` (its train split; the states follow
from the stream alone), where the short u2 arc that ends the singular arc turns from the lower to the upper bound
between states 5 and 6. The warm steps must pass the solver's acceptance criteria (target, H ≡ 0,
minimum principle along every arc), take the 'warm' path (no direct solve), and land on the extremal a cold solve
of the same state finds: t_f within 1e-9 s and λ0 within 1e-6 (both converge to a residual of 1e-11 in model units
with RK4 at 2000 steps per second; their step counts differ, from the guesses' arc durations, and the observed
differences are about 1e-13 s).
"""
import numpy as np
import pytest

from lander_guidance.optimal.singular import split_mode
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.warm_arcs import neighbour_structures
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-toc')
# states 4, 5, 6 of the random stream of walk 0 (train split, seed 2018): x, z [m], vx, vz [m/s], θ [rad]; the walk
# itself stops at state 3 (v_z > 1 m/s, out of A); state 4 is 0.5 % of the v_z range out of A, 5 and 6 are in it
WALK_STATES = (np.array([-0.3725083503440578, 6.3216682541677915, 0.8674684828271757, 1.0051574713622249,
                         -0.24002706221253833]),
               np.array([-0.4696595106199569, 6.568289234975794, 0.8872466617231312, 0.9753810491513707,
                         -0.23803386506794988]),
               np.array([-0.6121262251099953, 6.648675288584914, 0.8799035626333251, 0.9800977509931539,
                         -0.24543493897212368]))
FINAL_TIME_TOLERANCE_S = 1e-9
COSTATE_TOLERANCE = 1e-6


def _modes(variant):
    return [mode for mode, _ in variant]


def test_the_neighbours_own_structure_comes_first_then_a_short_arc_flipped_then_left_out():
    arcs = [('lower/lower', 0.5), ('upper/upper', 0.6), ('singular/upper', 0.5), ('lower/upper', 0.02)]
    variants = neighbour_structures(arcs, final_time=1.62)
    assert _modes(variants[0]) == _modes(arcs)
    # the short last arc (0.02 < 5 % of 1.62 s) at the other u2 bound, then gone, then at the other u1 bound
    assert _modes(variants[1]) == ['lower/lower', 'upper/upper', 'singular/upper', 'upper/upper']
    assert _modes(variants[2]) == ['lower/lower', 'upper/upper', 'singular/upper']
    assert variants[2][-1][1] == pytest.approx(0.52)  # the short arc's duration given to the one before
    assert _modes(variants[3]) == ['lower/lower', 'upper/upper', 'singular/upper', 'lower/lower']
    assert len(variants) == 4
    # durations are kept, so the guess of a flipped structure is the neighbour's own
    assert [d for _, d in variants[1]] == [0.5, 0.6, 0.5, 0.02]


def test_a_flip_that_meets_an_equal_neighbour_merges_and_no_variant_starts_singular():
    arcs = [('upper/upper', 0.01), ('lower/upper', 0.9), ('singular/upper', 0.3), ('upper/upper', 0.4)]
    variants = neighbour_structures(arcs, final_time=1.61)
    modes = [_modes(v) for v in variants]
    assert ['lower/upper', 'singular/upper', 'upper/upper'] in modes  # the first arc flipped, merged
    assert variants[modes.index(['lower/upper', 'singular/upper', 'upper/upper'])][0][1] == pytest.approx(0.91)
    assert all(split_mode(m[0])[0] != 'singular' for m in modes)
    assert len({tuple(m) for m in modes}) == len(modes)


def test_no_short_arc_no_variant():
    arcs = [('lower/lower', 0.5), ('upper/upper', 0.6)]
    assert neighbour_structures(arcs, final_time=1.1) == [arcs]


def test_a_thrust_pulse_is_born_across_a_u2_reversal_and_a_short_pulse_dies_as_a_whole():
    # walk 1 of seed 2018: the full-thrust pulse where u2 reverses at 0.74 s appears between two states
    plain = [('lower/lower', 0.74), ('upper/lower', 0.39), ('upper/upper', 0.32), ('singular/upper', 0.58),
             ('lower/upper', 0.11)]
    born = neighbour_structures(plain, final_time=2.14)
    pulse = ['lower/lower', 'lower/upper', 'upper/upper', 'upper/lower', 'upper/upper', 'singular/upper',
             'lower/upper']
    assert pulse in [_modes(v) for v in born]
    guess = born[[_modes(v) for v in born].index(pulse)]
    assert [d for _, d in guess][:4] == pytest.approx([0.739, 0.001, 0.001, 0.389])  # t_f kept
    with_pulse = [('lower/lower', 0.744), ('lower/upper', 0.0015), ('upper/upper', 0.0018), ('upper/lower', 0.38),
                  ('upper/upper', 0.33), ('singular/upper', 0.58), ('lower/upper', 0.11)]
    gone = [_modes(v) for v in neighbour_structures(with_pulse, final_time=2.15)]
    assert _modes(plain) == gone[3]  # after its two arcs flipped, the pulse left out as a whole


@pytest.fixture(scope='module')
def walk():
    """Cold at state 4, then warm to 5 and 6, and a cold solve of 6: (solver, solutions, paths)."""
    solver = IndirectSolver(problem=PROBLEM)
    cold4 = solver.solve(initial_state=WALK_STATES[0])
    assert solver.criteria.rejects(cold4) is None
    warm5 = solver.solve(initial_state=WALK_STATES[1], previous=cold4)
    path5 = solver.last_path
    warm6 = solver.solve(initial_state=WALK_STATES[2], previous=warm5)
    path6 = solver.last_path
    cold6 = IndirectSolver(problem=PROBLEM).solve(initial_state=WALK_STATES[2])
    return solver, (cold4, warm5, warm6, cold6), (path5, path6)


def test_warm_steps_pass_and_take_the_warm_path(walk):
    solver, (cold4, warm5, warm6, _), paths = walk
    assert paths == ('warm', 'warm')
    for solution in (warm5, warm6):
        assert solver.criteria.rejects(solution) is None  # target, |H| <= 1e-6, minimum principle on every arc
        assert solution.final_state_error <= 1e-6 and solution.max_abs_hamiltonian <= 1e-6
    # state 5 keeps state 4's structure and is solved from its Jacobian: a few quasi-Newton steps, no
    # Levenberg-Marquardt start (which alone takes ~40 residual evaluations here)
    assert [a.mode for a in warm5.arcs] == [a.mode for a in cold4.arcs]
    assert warm5.iterations <= 16
    # between 5 and 6 the short u2 arc at the end turns from the lower bound to the upper one
    assert split_mode(warm5.arcs[-1].mode)[0] != split_mode(warm6.arcs[-1].mode)[0]


def test_the_warm_step_lands_on_the_cold_solve_of_the_same_state(walk):
    _, (_, _, warm6, cold6), _ = walk
    assert [a.mode for a in warm6.arcs] == [a.mode for a in cold6.arcs]
    assert abs(warm6.final_time - cold6.final_time) <= FINAL_TIME_TOLERANCE_S
    assert np.max(np.abs(warm6.costate0 - cold6.costate0)) <= COSTATE_TOLERANCE
    assert abs(warm6.cost - cold6.cost) <= FINAL_TIME_TOLERANCE_S  # the cost is t_f itself


def test_the_former_warm_step_is_kept_behind_the_flag():
    assert IndirectSolver(problem=PROBLEM).warm_neighbours
    assert not IndirectSolver(problem=PROBLEM, warm_neighbours=False).warm_neighbours


def test_the_band_split_of_the_excess_time_adds_up_to_the_lag_at_entry():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location('optimality_tail',
                                                  Path(__file__).parents[1] / 'bench' / 'optimality_tail.py')
    tail = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tail)
    # optimal: distance 40 -> 0 linearly over 2 s; flight: the same to 10 units, then 1 s at 10 -> 5, then on
    optimal_t = np.linspace(0.0, 2.0, 201)
    optimal_d = 40.0 * (1.0 - optimal_t / 2.0)
    flight_t = np.array([0.0, 1.5, 2.5, 2.75])
    flight_d = np.array([40.0, 10.0, 5.0, 0.0])
    parts = tail.band_excess(flight_times=flight_t, flight_distances=flight_d, optimal_times=optimal_t,
                             optimal_distances=optimal_d, entry_distance=1.0, bands=(30.0, 10.0, 5.0, 2.0))
    # lag: none until 10 units (both there at 1.5 s), 2.5 - 1.75 s gained between 10 and 5, none after (the
    # flight then closes at 20 units/s, as fast as the optimal one)
    assert parts == pytest.approx([0.0, 0.0, 0.75, 0.0, 0.0], abs=1e-12)
    lag = (tail.first_time_within(flight_t, flight_d, 1.0) - tail.first_time_within(optimal_t, optimal_d, 1.0))
    assert sum(parts) == pytest.approx(lag, abs=1e-12)


def test_a_u2_switch_opens_into_a_short_singular_arc():
    # walk 2 of seed 7: the bang-bang '...-lower/upper-upper/upper' of one state is '...-lower/upper-singular/upper-
    # upper/upper' at the next (a singular arc of 0.012 s where u2 switched)
    arcs = [('upper/lower', 0.38), ('upper/upper', 0.10), ('lower/upper', 0.095), ('lower/lower', 0.34),
            ('lower/upper', 0.465), ('upper/upper', 0.355)]
    variants = neighbour_structures(arcs, final_time=1.735)
    born = ['upper/lower', 'upper/upper', 'lower/upper', 'lower/lower', 'lower/upper', 'singular/upper', 'upper/upper']
    assert born in [_modes(v) for v in variants]
    guess = variants[[_modes(v) for v in variants].index(born)]
    assert [d for _, d in guess][4:] == pytest.approx([0.464, 0.002, 0.354])
    assert sum(d for _, d in guess) == pytest.approx(1.735)
