"""Replay data for fine-tuning a model on new labels without its old data: its own flights, labelled by itself.

The model's data (for QUAD-TOC the paper-scale walks and the aggregated and hover groups) may be gone; fine-tuning on
new labels alone then loses what only the old data taught (QUAD-TOC: entering the success region, docs/aggregation.md).
This flies ``--model`` from ``--flights`` starts uniform in A (``--seed``; keep it apart from the evaluation's) as
``lander evaluate`` flies it, and writes every tick's state with the model's own control (clipped to the bounds) as
the train split of a dataset, one trajectory per flight (``--out``, to pass as ``lander train --extra-data``). With
``--far-from`` a copy of ``--data`` is written too (``--data-out``) whose train pairs closer than that many tolerance
units to the target are left out, so that near the target the replay alone speaks.

    .venv/bin/python bench/replay_by_distillation.py --model models/quad_toc --problem quad-toc --flights 300 \
        --seed 7 --out data/toc/replay.h5 [--data data/toc/quad_toc.h5 --far-from 5 --data-out data/toc/far.h5]
"""
from __future__ import annotations

import argparse

import numpy as np


def _split(states, controls, times, trajectory):
    from lander_guidance.data.store import Split

    ids = np.unique(trajectory)
    return Split(state=states, control=controls, time=times, trajectory=trajectory.astype(np.int64),
                 trajectories={'initial_state': np.array([states[trajectory == k][0] for k in ids]),
                               'walk': ids, 'step': np.zeros_like(ids)})


def replay(*, model: str, problem_name: str, flights: int, seed: int) -> dict:
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.offline import _init, _worker, draw_initial_states

    _init(problem_name, model)
    problem = _worker['problem']
    states, controls, times, trajectory = [], [], [], []
    for k, x0 in enumerate(draw_initial_states(problem_name=problem_name, n=flights, seed=seed)):
        run = fly(problem=problem, policy=_worker['new_policy'](), initial_state=x0, settings=_worker['settings'])
        states.append(run.states[:-1])
        controls.append(run.controls)  # the model's own control at each tick, clipped as flown
        times.append(run.times[:-1])
        trajectory.append(np.full(len(run.controls), k))
    return {'state': np.concatenate(states), 'control': np.concatenate(controls), 'time': np.concatenate(times),
            'trajectory': np.concatenate(trajectory)}


def main() -> None:
    from lander_guidance.data.store import read_attrs, read_split, write_dataset
    from lander_sim.problems import get_problem

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--model', required=True)
    parser.add_argument('--problem', required=True)
    parser.add_argument('--flights', type=int, default=300)
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--out', required=True)
    parser.add_argument('--data', default=None, help='a dataset of the problem (its attributes are copied)')
    parser.add_argument('--far-from', type=float, default=None, help='tolerance units')
    parser.add_argument('--data-out', default=None)
    args = parser.parse_args()
    pairs = replay(model=args.model, problem_name=args.problem, flights=args.flights, seed=args.seed)
    attrs = read_attrs(args.data) if args.data else {'problem': args.problem}
    attrs = dict(attrs, seed=args.seed, generator={'method': f'replay: flights of {args.model} labelled by it',
                                                   'flights': args.flights})
    write_dataset(args.out, attrs=attrs, splits={'train': _split(pairs['state'], pairs['control'], pairs['time'],
                                                                 pairs['trajectory'])})
    print(f'{args.out}: {len(pairs["time"])} replay pairs from {args.flights} flights')
    if args.far_from is not None and args.data and args.data_out:
        problem = get_problem(args.problem)
        train, validation = read_split(args.data, 'train'), read_split(args.data, 'validation')
        keep = problem.tolerance_units_distance(train.state) > args.far_from
        far = _split(train.state[keep], train.control[keep], train.time[keep], train.trajectory[keep])
        write_dataset(args.data_out, attrs=read_attrs(args.data), splits={'train': far, 'validation': validation})
        print(f'{args.data_out}: {int(keep.sum())} of {len(keep)} train pairs farther than {args.far_from:g} units')


if __name__ == '__main__':
    main()
