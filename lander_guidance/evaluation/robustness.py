"""Guidance laws side by side under dispersions: success, cost excess and compute, per dispersion level.

Each initial state is solved once undispersed (the optimum every law's cost is measured against), then flown by
every law at every level of the dispersion set (``lander_sim.dispersions.DISPERSION_LEVELS``, × the set), landing
``i`` always with the errors of ``landing_seed(seed, i)``: the same draws for every law, scaled by the level. A
landing's cost is that of the controls the actuators applied, judged on the true states (``evaluate_landing``).
One task per initial state, on local processes or a Dask cluster (``lander_guidance.parallel``).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from lander_guidance.baselines.laws import make_policy
from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_sim.dispersions import DISPERSION_LEVELS, DispersionSet, LandingErrors, landing_seed
from lander_sim.problems import get_problem


NOMINAL_ERRORS = LandingErrors(thrust_scale=1.0, steering_scale=1.0, steering_bias=0.0, mass_ratio=1.0,
                               isp_ratio=1.0, gravity_ratio=1.0)  # the draw of a set without constant errors


class TimedPolicy:
    """``policy`` with the wall time [s] of each call kept in ``step_times``."""

    def __init__(self, policy: Callable) -> None:
        self.policy = policy
        self.step_times: list[float] = []

    def __call__(self, state: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        u = self.policy(state)
        self.step_times.append(time.perf_counter() - start)
        return u


def fly_state(*, problem_name: str, model_dir: str, initial_state: np.ndarray, index: int, seed: int,
              dispersions: DispersionSet, levels: tuple[float, ...], laws: tuple[str, ...],
              thrust_margin: float = 0.0, compensate_delay: bool = False,
              filter_navigation: bool = False, thrust_margin_rule: str = 'stateless',
              dispersed_reference: bool = False, terminal_radius_tu: float = 0.0,
              estimate_thrust: bool = False, compensate_baselines: bool = False,
              terminal_reach_s: float = 0.0, terminal_reach_pace_s: float = 0.0,
              fallback: dict | None = None) -> list[dict]:
    """One initial state: its undispersed optimum, then every law at every level; one record per flight. The DNN
    is flown with ``thrust_margin`` (a fraction of the thrust; ``learning.margin``, by ``thrust_margin_rule``:
    'stateless' or 'final-burn', ``learning.final_burn``), with ``compensate_delay``
    its state predicted over the level's latency plus delay (``learning.prediction``), and with
    ``filter_navigation`` through the navigation filter designed for ``dispersions`` as given (×1) at every level
    (``learning.filtering``), within ``terminal_radius_tu`` of the target handing over to the terminal regulator
    (``learning.terminal``; 0: off; with ``terminal_reach_s`` [s] its reach, 0: off; with ``terminal_reach_pace_s`` [s] the
    reach's attitude pace, 0: off), with ``fallback`` (``make_policy``'s ``fallback_model``, ``fallback_radius_tu``
    and ``fallback_window_s``; None: off) its domain guard (``learning.domain_guard``), and with ``estimate_thrust``
    corrected for its thrust acceleration estimated in flight, the estimate designed for ``dispersions`` as given
    at every level and told the level's latency plus delay (``learning.thrust_estimate``).
    With ``compensate_baselines`` the other laws are asked at their state predicted over the level's latency plus
    delay as well (the same prediction). With ``dispersed_reference`` each record also has ``optimality_error_dispersed``,
    the cost excess over the optimum of the level's dispersed vehicle itself (``optimal.dispersed``; at ×0 the
    undispersed optimum), and that optimum's cost and draw."""
    from lander_guidance.learning.policy import load_policy
    from lander_guidance.optimal.solve import IndirectSolver

    problem = get_problem(problem_name)
    settings = LoopSettings()
    solver = IndirectSolver(problem=problem)
    optimal = solver.solve(initial_state=initial_state)
    accepted = solver.criteria.rejects(optimal) is None
    dense = solver.dense_trajectory(optimal) if accepted else None
    dnn = load_policy(model_dir) if 'dnn' in laws else None
    records = []
    for level in levels:
        scaled = dispersions.scaled(level)
        known_delay = scaled.state_latency_s + scaled.control_delay_s
        baseline_options = {'compensated_delay_s': known_delay if compensate_baselines else 0.0}
        dnn_options = {'thrust_margin': thrust_margin, 'thrust_margin_rule': thrust_margin_rule,
                       'compensated_delay_s': known_delay if compensate_delay else 0.0,
                       'navigation_filter': dispersions if filter_navigation else None,
                       'terminal_radius_tu': terminal_radius_tu, 'terminal_reach_s': terminal_reach_s,
                       'terminal_reach_pace_s': terminal_reach_pace_s,
                       'thrust_estimate': dispersions if estimate_thrust else None,
                       'thrust_estimate_delay_s': known_delay, **(fallback or {})}
        reference = (dispersed_reference_of(problem=problem, dispersions=scaled, seed=seed, index=index,
                                            initial_state=initial_state, nominal=optimal if accepted else None,
                                            nominal_dense=dense) if dispersed_reference else None)
        for law in laws:
            policy = TimedPolicy(make_policy(law=law, problem=problem, dnn=dnn,
                                             optimal=optimal if accepted else None,
                                             control_rate_hz=settings.control_rate_hz,
                                             **(dnn_options if law == 'dnn' else baseline_options)))
            start = time.perf_counter()
            run = fly(problem=problem, policy=policy, initial_state=initial_state, settings=settings,
                      dispersions=scaled, dispersion_seed=landing_seed(seed, index))
            compute = time.perf_counter() - start
            evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states,
                                          controls=run.applied_controls, optimal=optimal if accepted else None,
                                          optimal_dense=dense)
            records.append({'index': index, 'law': law, 'level': level, 'success': evaluation.success,
                            'optimality_error': evaluation.optimality_error, 'cost': evaluation.cost,
                            'optimal_solved': bool(accepted), 'end_reason': run.end_reason,
                            'distance_tolerance_units': evaluation.distance_tolerance_units,
                            'distance_r': evaluation.distance_r, 'distance_v': evaluation.distance_v,
                            'step_time_median_s': float(np.median(policy.step_times)) if policy.step_times else None,
                            'step_time_max_s': float(np.max(policy.step_times)) if policy.step_times else None,
                            'guidance_s': float(np.sum(policy.step_times)), 'flight_s': compute,
                            'initial_state': [float(v) for v in initial_state]})
            records[-1].update(replan_record(policy.policy))
            if reference is not None:
                records[-1].update(reference.record(problem=problem, run=run))
    return records


def replan_record(policy: Callable) -> dict:
    """A re-planning policy's (MPC's) fields of a flight's record: ``replans``, its re-plans by the kind of plan
    they flew (``baselines.mpc.PLAN_KINDS`` or 'failed'), and ``replan_log``, [tick, kind, why the problem's own
    re-plan failed or None] of each; none for a policy without re-plans."""
    while getattr(policy, 'replan_kinds', None) is None and hasattr(policy, 'policy'):
        policy = policy.policy  # the re-planning policy inside a wrapper (the delay compensation)
    kinds = getattr(policy, 'replan_kinds', None)
    if kinds is None:
        return {}
    return {'replans': dict(kinds), 'replan_log': [[int(tick), kind, why] for tick, kind, why in policy.replan_log]}


@dataclass(frozen=True, kw_only=True)
class DispersedReference:
    """The optimum a level's dispersed vehicle could fly from the state (``optimal.dispersed``): the solution,
    its dense trajectory and its cost as a landing's is taken (None where it was not accepted), and the draw."""

    optimal: object
    dense: tuple | None
    cost: float | None
    errors: dict

    def record(self, *, problem, run) -> dict:
        """The record's fields of this reference for one flight ``run``: ``optimality_error_dispersed`` (the cost
        excess of the flight over this optimum, to the same distance from the target as ``optimality_error``),
        ``dispersed_optimal_cost`` (its whole cost), ``dispersed_optimal_solved`` and ``landing_errors``."""
        solved = self.dense is not None
        evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states,
                                      controls=run.applied_controls, optimal=self.optimal if solved else None,
                                      optimal_dense=self.dense)
        return {'optimality_error_dispersed': evaluation.optimality_error,
                'dispersed_optimal_cost': self.cost if solved else None,
                'dispersed_optimal_solved': solved, 'landing_errors': self.errors}


def dispersed_reference_of(*, problem, dispersions: DispersionSet, seed: int, index: int,
                           initial_state: np.ndarray, nominal, nominal_dense) -> DispersedReference:
    """The optimum of landing ``index``'s vehicle under ``dispersions`` (the level flown), warm from the nominal
    optimum; a set without constant errors (×0) flies the nominal vehicle, whose optimum is ``nominal``."""
    from lander_guidance.optimal.dispersed import dispersed_optimum
    from lander_sim.dispersions import landing_errors

    landing = landing_seed(seed, index)
    errors = landing_errors(dispersions=dispersions, model=problem.model, seed=landing)
    if errors == NOMINAL_ERRORS:
        return DispersedReference(optimal=nominal, dense=nominal_dense, errors=errors.as_dict(),
                                  cost=float(nominal.cost) if nominal_dense is not None else None)
    optimum = dispersed_optimum(problem=problem, dispersions=dispersions, seed=landing,
                                initial_state=initial_state, nominal=nominal)
    return DispersedReference(optimal=optimum.solution, dense=optimum.dense, errors=errors.as_dict(),
                              cost=optimum.cost if optimum.accepted else None)


def summarise_law(records: list[dict]) -> dict:
    """Success rate, mean cost excess of the successful landings (fraction), median step time [µs], compute."""
    n = len(records)
    successes = [r for r in records if r['success']]
    excess = [r['optimality_error'] for r in successes if r['optimality_error'] is not None]
    medians = [r['step_time_median_s'] for r in records if r['step_time_median_s'] is not None]
    dispersed, replans = {}, {}
    if any('replans' in r for r in records):  # the re-plans of all its landings by kind (MPC)
        kinds = [kind for r in records for kind in r.get('replans', {})]
        replans = {'replans': {kind: sum(r.get('replans', {}).get(kind, 0) for r in records)
                               for kind in dict.fromkeys(kinds)}}
    if any('optimality_error_dispersed' in r for r in records):
        values = [r['optimality_error_dispersed'] for r in successes if r.get('optimality_error_dispersed') is not None]
        dispersed = {'optimality_error_dispersed': float(np.mean(values)) if values else None,
                     'optimality_error_dispersed_median': float(np.median(values)) if values else None}
    return {
        'n': n,
        'success_rate': len(successes) / n if n else None,
        'optimality_error': float(np.mean(excess)) if excess else None,
        'optimality_error_median': float(np.median(excess)) if excess else None,
        'step_time_us': 1e6 * float(np.median(medians)) if medians else None,
        'step_time_max_us': 1e6 * max(r['step_time_max_s'] for r in records) if medians else None,
        'guidance_per_landing_s': float(np.mean([r['guidance_s'] for r in records])) if n else None,
        'end_reasons': {reason: sum(1 for r in records if r['end_reason'] == reason)
                        for reason in sorted({r['end_reason'] for r in records})},
        **dispersed,
        **replans,
    }


def summarise(*, records: list[dict], laws: tuple[str, ...], levels: tuple[float, ...]) -> dict:
    """Per law: its figures at level 1 (the set as given; the only level without dispersions) and by level."""
    main_level = 1.0 if 1.0 in levels else levels[0]
    out = {}
    for law in laws:
        mine = [r for r in records if r['law'] == law]
        by_level = {f'{level:g}': summarise_law([r for r in mine if r['level'] == level]) for level in levels}
        out[law] = {**by_level[f'{main_level:g}'], 'level': main_level, 'by_level': by_level}
    return out


def run_robustness(*, problem: str, model_dir: str | Path, states: np.ndarray, seed: int,
                   dispersions: DispersionSet, laws: tuple[str, ...], workers: int | None = None,
                   scheduler: str | None = None, progress: bool = True, thrust_margin: float = 0.0,
                   compensate_delay: bool = False, filter_navigation: bool = False,
                   thrust_margin_rule: str = 'stateless', dispersed_reference: bool = False,
                   terminal_radius_tu: float = 0.0, estimate_thrust: bool = False,
                   compensate_baselines: bool = False, terminal_reach_s: float = 0.0,
                   terminal_reach_pace_s: float = 0.0, fallback: dict | None = None) -> list[dict]:
    """``fly_state`` of every initial state on the backend (``open_backend``), in index order; the DNN with that
    thrust margin by that rule (``learning.margin``, ``learning.final_burn``), with ``compensate_delay`` its delay
    compensation (``learning.prediction``) and with ``filter_navigation`` its navigation filter
    (``learning.filtering``), with ``terminal_radius_tu`` its terminal regulator, ``terminal_reach_s`` its reach and
    ``terminal_reach_pace_s`` the reach's attitude pace (``learning.terminal``), with ``fallback`` its domain guard
    (``learning.domain_guard``; ``fly_state``'s), with ``estimate_thrust`` its thrust estimate (``learning.thrust_estimate``); with ``compensate_baselines`` the other
    laws' delay compensation; with ``dispersed_reference`` each
    flight also measured against its dispersed vehicle's optimum."""
    from tqdm import tqdm

    from lander_guidance.parallel import open_backend, run_tasks

    levels = (0.0,) if dispersions.is_zero else DISPERSION_LEVELS
    backend = open_backend(workers=workers, scheduler=scheduler)
    results: dict[int, list[dict]] = {}
    tasks = ((index, {'problem_name': problem, 'model_dir': str(model_dir),
                      'initial_state': np.asarray(x0, dtype=float), 'index': index, 'seed': seed,
                      'dispersions': dispersions, 'levels': levels, 'laws': laws, 'thrust_margin': thrust_margin,
                      'compensate_delay': compensate_delay, 'filter_navigation': filter_navigation,
                      'thrust_margin_rule': thrust_margin_rule, 'dispersed_reference': dispersed_reference,
                      'terminal_radius_tu': terminal_radius_tu, 'estimate_thrust': estimate_thrust,
                      'compensate_baselines': compensate_baselines, 'terminal_reach_s': terminal_reach_s,
                      'terminal_reach_pace_s': terminal_reach_pace_s, 'fallback': fallback})
             for index, x0 in enumerate(states))
    failed = True
    try:
        with tqdm(total=len(states), desc=f'{problem} robustness', unit='state', file=sys.stderr,
                  disable=not progress) as bar:
            def kept(index: int, records: list[dict]) -> None:
                results[index] = records
                bar.update(1)

            run_tasks(backend=backend, function=fly_state, tasks=tasks, done=kept)
        failed = False
    finally:
        backend.close(failed=failed)
    return [record for index in sorted(results) for record in results[index]]


def plot_levels(*, summary: dict, path: str | Path, title: str) -> None:
    """Success rate and mean cost excess against the dispersion level, one line per law."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for law, figures in summary.items():
        levels = [float(level) for level in figures['by_level']]
        rows = list(figures['by_level'].values())
        left.plot(levels, [100.0 * (r['success_rate'] or 0.0) for r in rows], marker='o', label=law)
        right.plot(levels, [100.0 * r['optimality_error'] if r['optimality_error'] is not None else math.nan
                            for r in rows], marker='o', label=law)
    left.set(xlabel='dispersion level (x the set)', ylabel='success [%]', ylim=(0, 105))
    right.set(xlabel='dispersion level (x the set)', ylabel='cost excess over the undispersed optimum [%]')
    for axis in (left, right):
        axis.grid(True, alpha=0.3)
        axis.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
