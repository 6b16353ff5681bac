"""Where a QUAD-TOC model loses time against the time optimum: the landings of ``lander evaluate``, split by distance.

The states of ``lander evaluate --problem quad-toc --n N --seed S`` are flown and scored exactly as it flies and
scores them (``closed_loop.fly``, ``metrics.evaluate_landing``, the optimal landing from ``IndirectSolver.solve``),
so the summary line repeats its success rate and optimality error. The optimal landings are kept under
``--cache`` (one pickle per state, written then renamed): a second model on the same states is flown and scored
without solving again, and a killed run goes on where it stopped.

For each landing the excess time (flight time to its first entry into the success region, against the optimal
time to the same distance, the optimality error × that time) is split by distance to the target, in tolerance
units: for each threshold D of ``--bands`` (descending) the flight's and the optimal trajectory's first times
within D; the excess gained between two thresholds is the difference of their lags there. The bands add up to the
excess. Printed: the summary, the share of the total excess by band (all landings), and the ``--top`` landings
with the largest optimality error, band by band.

    .venv/bin/python bench/optimality_tail.py --model models/quad_toc --cache data/evalcache [--n 200] [--seed 0]
        [--records OUT.jsonl] [--top 10] [--bands 30,10,5,2]
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import time
from pathlib import Path

import numpy as np


def first_time_within(times: np.ndarray, distances: np.ndarray, radius: float) -> float:
    """The first time [s] at which ``distances`` (tolerance units, along ``times``) reach ``radius``, linear
    between samples; 0 when the first sample is already within, the last time when it never gets there."""
    inside = np.flatnonzero(distances <= radius)
    if inside.size == 0:
        return float(times[-1])
    i = int(inside[0])
    if i == 0:
        return float(times[0])
    w = (distances[i - 1] - radius) / (distances[i - 1] - distances[i])
    return float(times[i - 1] + w * (times[i] - times[i - 1]))


def band_excess(*, flight_times: np.ndarray, flight_distances: np.ndarray, optimal_times: np.ndarray,
                optimal_distances: np.ndarray, entry_distance: float, bands: tuple[float, ...]) -> list[float]:
    """Excess time [s] gained in each band: before the first threshold of ``bands`` (descending), between each two,
    and from the last one to ``entry_distance`` (where the flight entered the success region); they add up to the
    flight's lag at ``entry_distance``. For a time-optimal problem the cost is the time, so the lag at the entry is
    the excess cost."""
    radii = [r for r in bands if r > entry_distance] + [entry_distance]
    lags = [first_time_within(flight_times, flight_distances, r) - first_time_within(optimal_times, optimal_distances, r)
            for r in radii]
    return [lags[0]] + [b - a for a, b in zip(lags, lags[1:])] + [0.0] * (len(bands) + 1 - len(radii))


def _optimal(solver, x0: np.ndarray, path: Path) -> dict:
    if path.exists():
        with open(path, 'rb') as f:
            return pickle.load(f)
    started = time.process_time()
    optimal = solver.solve(initial_state=x0)
    accepted = solver.criteria.rejects(optimal) is None
    entry = {'optimal': optimal, 'accepted': accepted,
             'dense': solver.dense_trajectory(optimal) if accepted else None, 'cpu_s': time.process_time() - started}
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as f:
        pickle.dump(entry, f)
    os.replace(tmp, path)
    return entry


def run(*, model: str, cache: Path, n: int, seed: int, bands: tuple[float, ...]) -> tuple[dict, list[dict]]:
    from threadpoolctl import threadpool_limits

    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import _init, _worker, draw_initial_states, summarise

    cache.mkdir(parents=True, exist_ok=True)
    states = draw_initial_states(problem_name='quad-toc', n=n, seed=seed)
    _init('quad-toc', model)  # as `lander evaluate` sets up each worker
    problem, solver, settings = _worker['problem'], _worker['solver'], _worker['settings']
    records = []
    with threadpool_limits(limits=1):
        for i, x0 in enumerate(states):
            entry = _optimal(solver, x0, cache / f'seed{seed}_{i:05d}.pkl')
            run_ = fly(problem=problem, policy=_worker['new_policy'](), initial_state=x0, settings=settings)
            evaluation = evaluate_landing(problem=problem, times=run_.times, states=run_.states,
                                          controls=run_.controls,
                                          optimal=entry['optimal'] if entry['accepted'] else None,
                                          optimal_dense=entry['dense'])
            record = evaluation.as_dict()
            record.update(index=i, initial_state=[float(v) for v in x0], end_reason=run_.end_reason,
                          optimal_solved=bool(entry['accepted']), flight_time=float(run_.times[-1]))
            if entry['accepted'] and record['optimality_error'] is not None:
                distances = problem.tolerance_units_distance(run_.states)
                inside = [k for k, x in enumerate(run_.states) if problem.in_success_region(x)]
                cut = (inside[0] if inside else int(np.argmin(distances))) + 1
                dense_times, rows, _ = entry['dense']
                record['band_excess_s'] = band_excess(
                    flight_times=run_.times[:cut], flight_distances=distances[:cut], optimal_times=dense_times,
                    optimal_distances=problem.tolerance_units_distance(rows[:, :problem.model.n_state]),
                    entry_distance=float(distances[cut - 1]), bands=bands)
                record['optimal_time_to_entry_s'] = float(record['optimal_cost'])
            records.append(record)
    summary = summarise(records)
    summary.pop('failures')
    return summary, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', required=True)
    parser.add_argument('--cache', required=True, type=Path, help='directory of the optimal landings, reused')
    parser.add_argument('--n', type=int, default=200)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--bands', default='30,10,5,2', help='thresholds in tolerance units, descending')
    parser.add_argument('--top', type=int, default=10)
    parser.add_argument('--records', default=None, help='write every landing as JSON lines here')
    args = parser.parse_args()
    bands = tuple(float(v) for v in args.bands.split(','))
    summary, records = run(model=args.model, cache=args.cache, n=args.n, seed=args.seed, bands=bands)
    print(json.dumps({k: summary[k] for k in ('n', 'success_rate', 'optimality_error', 'optimality_error_median',
                                              'optimality_error_max', 'optimal_unsolved')}))
    if args.records:
        with open(args.records, 'w') as f:
            for record in records:
                f.write(json.dumps(record) + '\n')
    scored = [r for r in records if 'band_excess_s' in r]
    labels = [f'>{bands[0]:g}'] + [f'{a:g}-{b:g}' for a, b in zip(bands, bands[1:])] + [f'{bands[-1]:g}-entry']
    total = np.sum([r['band_excess_s'] for r in scored], axis=0)
    print('excess time by band (tolerance units), all landings: '
          + ', '.join(f'{label} {s:.3f} s ({s / total.sum():.0%})' for label, s in zip(labels, total)))
    print(f'{"#":>4} {"error":>7} {"t_opt":>6} ' + ' '.join(f'{label:>9}' for label in labels) + '  initial state')
    for r in sorted(scored, key=lambda r: -r['optimality_error'])[:args.top]:
        print(f'{r["index"]:>4} {r["optimality_error"]:>7.2%} {r["optimal_time_to_entry_s"]:>6.3f} '
              + ' '.join(f'{s:>9.3f}' for s in r['band_excess_s'])
              + '  (' + ', '.join(f'{v:.3g}' for v in r['initial_state']) + ')')


if __name__ == '__main__':
    main()
