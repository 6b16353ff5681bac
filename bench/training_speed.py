"""The default training preset against the paper's, side by side in one run, on the same data and network.

Both train the network of one control (5 hidden layers of 32 ReLU units, the control's default output) on
the same random subset of a dataset's training trajectories, one CPU thread each, one after the other: the
paper preset (SGD, learning rate 1e-3, momentum 0.9, batch 8, patience 5) until early stopping or
``--paper-time-limit``, then the default preset (Adam, cosine schedule, batch 1024). Printed: each one's
final validation MAE (whole validation split) and time, and how long the default preset took to reach the
paper preset's validation MAE (per-epoch MAE on a fixed 100,000-pair subsample of the validation split),
as a fraction of the paper preset's time (the issue's goal: at most a tenth).

    .venv/bin/python bench/training_speed.py --data data/paper/quad_qc.h5 --problem quad-qc --control u2
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from lander_guidance.learning.train import PRESETS, fit_control, load_training_data, resolve_outputs, validation_mae
from lander_sim.problems import get_problem

HISTORY_PAIRS = 100_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', required=True)
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--control', default='u2')
    parser.add_argument('--trajectories', type=int, default=2000, help='random training trajectories')
    parser.add_argument('--paper-time-limit', type=float, default=900.0, help='seconds for the paper preset')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    problem = get_problem(args.problem)
    index = problem.model.control_names.index(args.control)
    output = resolve_outputs(problem, None)[args.control]
    data = load_training_data(problem, args.data, seed=args.seed, train_trajectories=args.trajectories)
    pick = np.random.default_rng(args.seed).choice(len(data['val_x']), size=min(HISTORY_PAIRS, len(data['val_x'])),
                                                   replace=False)
    fit_data = {**data, 'val_x': data['val_x'][pick], 'val_u': data['val_u'][pick]}
    runs = {}
    for preset, limit in (('paper', args.paper_time_limit), ('default', None)):
        start = time.perf_counter()
        net, record = fit_control(problem=problem, data=fit_data, index=index, layers=5, units=32, hidden='relu',
                                  output=output, settings=PRESETS[preset], epoch_cap=PRESETS[preset].max_epochs or 10_000,
                                  time_limit_s=limit, seed=args.seed, progress=False)
        runs[preset] = {
            'time_s': time.perf_counter() - start, 'epochs': record['epochs'], 'best_epoch': record['best_epoch'],
            'history': record['history'],
            'validation_mae': validation_mae(net, data['val_x'], data['val_u'][:, index], net.bounds),
        }
    paper, default = runs['paper'], runs['default']
    target = paper['history']['validation_mae'][paper['best_epoch'] - 1]
    reached = next((t for t, mae in zip(default['history']['time_s'], default['history']['validation_mae'])
                    if mae is not None and mae <= target), None)
    print(json.dumps({
        'problem': args.problem, 'control': args.control, 'train_trajectories': args.trajectories,
        'pairs_fitted': data['record']['n_fit_pairs'], 'validation_pairs': data['record']['n_validation_pairs'],
        'paper': {k: v for k, v in paper.items() if k != 'history'},
        'default': {k: v for k, v in default.items() if k != 'history'},
        'paper_mae_on_history_subsample': target,
        'default_time_to_paper_mae_s': reached,
        'time_fraction': None if reached is None else reached / paper['time_s'],
    }, indent=1))


if __name__ == '__main__':
    main()
