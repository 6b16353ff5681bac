"""How smooth a study cell's control is along the validation trajectories, against the optimal control there.

Each cell is trained as ``lander study`` trains it (the same data subset, budget and seed: its MAE is the study's
record's), then evaluated at the states of every validation trajectory in time order, its output clipped to
the control bounds. Per trajectory: the total variation sum |u[k+1] - u[k]| and the mean |Δ²u| (the second
difference, which a kinked or chattering profile raises), both in control units; the means over trajectories are
printed for each cell and for the optimal control u* at the same states.

    .venv/bin/python bench/control_smoothness.py --data data/study_small --problem quad-qc --control u2 \\
        --pairs relu-bounded,tanh-bounded,softplus-bounded --train-trajectories 1500 --max-epochs 25
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def smoothness(u: np.ndarray, trajectory: np.ndarray, time: np.ndarray) -> dict:
    """Mean over trajectories of the total variation and of the mean |second difference| of ``u``."""
    variation, second = [], []
    for index in np.unique(trajectory):
        rows = np.flatnonzero(trajectory == index)
        profile = u[rows[np.argsort(time[rows], kind='stable')]]
        if len(profile) < 3:
            continue
        variation.append(float(np.sum(np.abs(np.diff(profile)))))
        second.append(float(np.mean(np.abs(np.diff(profile, n=2)))))
    return {'trajectories': len(variation), 'total_variation': float(np.mean(variation)),
            'mean_abs_second_difference': float(np.mean(second))}


def network_control(net, states: np.ndarray) -> np.ndarray:
    """The network's control at ``states``, clipped to its bounds (as the study's MAE takes it)."""
    import torch

    with torch.no_grad():
        x_n = net.normalise_input(torch.as_tensor(states, dtype=torch.float64)).float()
        return net.denormalise(net.forward_normalised(x_n).double()).clamp(*net.bounds).numpy()


def main() -> None:
    from lander_guidance.data.store import read_split
    from lander_guidance.learning.study import StudyBudget, StudyCell, dataset_path, fit_cell
    from lander_sim.problems import get_problem

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', required=True, help='folder of the study datasets (lander study --data)')
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--control', default='u2')
    parser.add_argument('--pairs', default='relu-bounded,tanh-bounded,softplus-bounded',
                        help='comma-separated hidden-output pairs of 5 × 32 cells')
    parser.add_argument('--train-trajectories', type=int, required=True)
    parser.add_argument('--max-epochs', type=int, required=True)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()

    path = dataset_path(args.data, args.problem)
    index = get_problem(args.problem).model.control_names.index(args.control)
    validation = read_split(path, 'validation')
    budget = StudyBudget(train_trajectories=args.train_trajectories, max_epochs=args.max_epochs, seed=args.seed)
    rows = [{'cell': 'optimal', 'validation_mae': 0.0,
             **smoothness(validation.control[:, index], validation.trajectory, validation.time)}]
    for pair in args.pairs.split(','):
        hidden, output = pair.split('-')
        cell = StudyCell(problem=args.problem, control=args.control, hidden_layers=4, units=32,
                         hidden=hidden, output=output)
        net, record = fit_cell(cell=cell, data_path=path, budget=budget)
        u = network_control(net, validation.state)
        rows.append({'cell': cell.name, 'validation_mae': record['validation_mae'], 'epochs': record['epochs'],
                     'train_time_s': record['train_time_s'],
                     **smoothness(u, validation.trajectory, validation.time)})
    for row in rows:
        print(json.dumps(row))


if __name__ == '__main__':
    main()
