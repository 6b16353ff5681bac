"""One flight of data aggregation, run in a worker: fly the networks, solve the optimal landing from the start
and from every picked state, and return the labelled trajectories as arrays (no file is touched).

A picked state is solved warm from the nearest stored extremal of the flight (the optimal trajectory from its
start, then each solved pick): the extremal's point nearest to the state (in units of the ranges of A), and the
tail of that extremal from there as the guess; by Bellman's principle that tail is the optimal landing from its
own first state. When the warm solve fails, the solver's own fallbacks follow (cold start, continuation in α,
arc structures).

Near the target the optimal landing from a state lasts a fraction of a second, and from inside the success
region it is not what the vehicle should do at all: there the data say **hover** (thrust balancing the weight,
no rotation, ``hover_control``), which is what the paper's networks do after reaching the target. Those pairs
are the flight's ticks inside the region, stored as one trajectory of their own (reason ``hover``).
"""
from __future__ import annotations

import json
import time
import warnings

import numpy as np
from scipy.linalg import LinAlgWarning

from lander_guidance.aggregation.picking import HOVER, REASONS, START, PickSettings, pick_states
from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.optimal.solution import OptimalSolution, tail_solution
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import Problem, get_problem

PAIRS_PER_TRAJECTORY = 100  # as the random walks store them: t_i = i t_f / 100, i = 0..99
SHORTEST_TAIL = 0.02  # a tail guess keeps at least this fraction of the extremal's t_f

_worker: dict = {}


def hover_control(model, state: np.ndarray) -> np.ndarray:
    """The control that holds the vehicle: the model's hover guess (thrust balancing the weight at the reference
    mass, no rotation, upright thrust), its thrust scaled with the state's mass where the model has one."""
    u = np.asarray(model.control_guess, dtype=float).copy()
    if 'm' in model.state_names:
        i = model.state_names.index('m')
        u[0] *= state[i] / model.scales[i]
    return model.clip_control(u)


def nearest_tail(*, problem: Problem, bank: list[tuple[OptimalSolution, tuple]], state: np.ndarray
                 ) -> OptimalSolution | None:
    """The tail, from the point nearest to ``state`` (SI, in units of the ranges of A), of the nearest extremal
    of ``bank`` (pairs of an extremal and its dense trajectory); None for an empty bank."""
    model = problem.model
    span = np.asarray(model.initial_area_upper, dtype=float) - np.asarray(model.initial_area_lower, dtype=float)
    best = None
    for solution, dense in bank:
        times, rows, _ = dense
        usable = np.flatnonzero(times <= (1.0 - SHORTEST_TAIL) * solution.final_time)
        gaps = np.linalg.norm((rows[usable, :model.n_state] - state) / span, axis=1)
        k = int(np.argmin(gaps))
        if best is None or gaps[k] < best[0]:
            best = (float(gaps[k]), solution, dense, int(usable[k]))
    if best is None:
        return None
    _, solution, dense, index = best
    return tail_solution(problem=problem, solution=solution, dense=dense, index=index)


def _worker_state(problem_name: str, model_dir: str, arc_structures: bool) -> tuple:
    from lander_guidance.learning.policy import load_policy

    key = (problem_name, model_dir, arc_structures)
    if _worker.get('key') != key:
        problem = get_problem(problem_name)
        _worker.update(key=key, problem=problem, policy=load_policy(model_dir),
                       solver=IndirectSolver(problem=problem, arc_structures=arc_structures))
    return _worker['problem'], _worker['policy'], _worker['solver']


def _columns(solutions: list[tuple[OptimalSolution, int, str]], flight: int) -> dict:
    """The arrays of the labelled trajectories of one flight: the pairs (``data.store`` split layout, trajectory
    ids from 0 within the flight) and the ``table_*`` columns of the trajectory table."""
    if not solutions:
        return {}
    return {
        'state': np.concatenate([s.states for s, _, _ in solutions]),
        'control': np.concatenate([s.controls for s, _, _ in solutions]),
        'time': np.concatenate([s.times for s, _, _ in solutions]),
        'trajectory': np.concatenate([np.full(len(s.times), k) for k, (s, _, _) in enumerate(solutions)]),
        'table_initial_state': np.array([s.initial_state for s, _, _ in solutions]),
        'table_costate0': np.array([s.costate0 for s, _, _ in solutions]),
        'table_final_time': np.array([s.final_time for s, _, _ in solutions]),
        'table_cost': np.array([s.cost for s, _, _ in solutions]),
        'table_walk': np.full(len(solutions), flight),
        'table_step': np.arange(len(solutions)),
        'table_tick': np.array([tick for _, tick, _ in solutions]),
        'table_reason': np.array([REASONS.index(reason) for _, _, reason in solutions]),
    }


def run_flight(*, problem_name: str, model_dir: str, initial_state: np.ndarray, area_level: int, flight: int,
               picking: PickSettings, label: bool = True, arc_structures: bool = True) -> dict:
    """Fly the model of ``model_dir`` from ``initial_state`` (episode limits of A_``area_level``), evaluate the
    landing against the optimal one from the same start and, with ``label``, solve the picked states.

    Returns ``{'flight', 'arrays', 'summary'}``: the labelled trajectories' arrays (``_columns``; empty when
    none) and a JSON-ready summary (the landing's evaluation, the picks, solves and their time).
    """
    from threadpoolctl import threadpool_limits

    started = time.perf_counter()
    problem, policy, solver = _worker_state(problem_name, model_dir, arc_structures)
    model = problem.model
    x0 = np.asarray(initial_state, dtype=float)
    with threadpool_limits(limits=1), warnings.catch_warnings():  # parallelism is across flights
        # a warm guess that does not converge may meet a singular Jacobian: that solve fails and the next
        # attempt follows (the solver's fallbacks); the warning would only repeat it
        warnings.simplefilter('ignore', LinAlgWarning)
        run = fly(problem=problem, policy=policy, initial_state=x0,
                  settings=LoopSettings(limits=problem.extended_limits(area_level)))
        optimal = solver.solve(initial_state=x0)
        accepted = solver.criteria.rejects(optimal) is None
        dense = solver.dense_trajectory(optimal) if accepted else None
        evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.controls,
                                      optimal=optimal if accepted else None, optimal_dense=dense)
        picks = pick_states(problem=problem, times=run.times, states=run.states, settings=picking,
                            optimal=(dense[0], dense[1][:, :model.n_state]) if accepted else None) if label else []
        bank = [(optimal, dense)] if accepted else []
        labelled: list[tuple[OptimalSolution, int, str]] = []
        if accepted and label:
            labelled.append((optimal, 0, START))  # the start itself, as a walk would store it
        rejected = 0
        for pick in (p for p in picks if p.reason != HOVER):
            x = run.states[pick.tick]
            guess = nearest_tail(problem=problem, bank=bank, state=x)
            solution = solver.solve(initial_state=x, previous=guess)
            if solver.criteria.rejects(solution) is None:
                bank.append((solution, solver.dense_trajectory(solution)))
                labelled.append((solution, pick.tick, pick.reason))
            else:
                rejected += 1
    hover_ticks = [p.tick for p in picks if p.reason == HOVER]
    if hover_ticks:  # one trajectory of hover pairs, the flight's ticks inside the success region
        states = run.states[hover_ticks]
        span = float(run.times[hover_ticks[-1]] - run.times[hover_ticks[0]])
        labelled.append((OptimalSolution(problem=problem.name, converged=True, message=HOVER,
                                         initial_state=states[0], final_time=span,
                                         nodes=np.full((1, 2 * model.n_state), np.nan), iterations=0,
                                         cost=0.0, times=run.times[hover_ticks] - run.times[hover_ticks[0]],
                                         states=states, controls=np.array([hover_control(model, x) for x in states])),
                         hover_ticks[0], HOVER))
    counts = {reason: sum(1 for p in picks if p.reason == reason) for reason in REASONS if reason not in (HOVER, START)}
    record = evaluation.as_dict()
    solved = sum(1 for _, _, reason in labelled if reason not in (HOVER, START))
    record.update(initial_state=[float(v) for v in x0], area_level=area_level, end_reason=run.end_reason,
                  optimal_solved=bool(accepted), picked=counts, solved=solved, rejected=rejected,
                  hover_pairs=len(hover_ticks), seconds=time.perf_counter() - started)
    return {'flight': flight, 'arrays': _columns(labelled, flight) if label else {},
            'summary': json.loads(json.dumps(record, default=float))}
