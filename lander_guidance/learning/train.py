"""Supervised training of one network per control on optimal state-action pairs (paper, "Training").

Data: the dataset's ``train`` split; a held-out 5 % of it (whole trajectories when the split has at
least 20 of them, else random pairs) drives early stopping (loss evaluated after every epoch,
patience in epochs). The validation MAE, in control units, of the prediction clipped to the control
bounds (what the deployed policy outputs) is computed on the ``validation`` split when the file has
one, else on the held-out part. Normalisation statistics come from the training part only.

Presets:

- ``paper``: SGD, learning rate 1e-3, momentum 0.9, batch 8, patience 5, until early stopping.
- ``default``: Adam, learning rate 3e-3 decayed by a cosine to 1 % over the budget (the larger of
  the fraction of ``max_epochs`` done and the fraction of ``time_limit_s`` spent), batch 1024
  (smaller on small sets so that an epoch has >= 32 steps, never below 32), patience 10, at most
  100 epochs (about 1.5 s per epoch on 1M pairs, 2 CPU threads).
- ``finetune``: the default preset from a lower learning rate (1e-3) and for at most 10 epochs, for training
  on from a model's weights (``init_model``; ``lander aggregate`` retrains so after each round).

A dataset's aggregated groups (on-policy data of ``lander aggregate``, ``data.store``) are fitted with its train
split, weighted ``aggregated_weight`` in the loss.

Per-control output default (``output=None``): ``bounded`` for every control with finite bounds (the
paper's choice for saturated, bang-bang-like profiles; both quad controls saturate), else ``linear``.

Ctrl-C stops training: the current network keeps its best weights so far, networks not yet started
are written untrained (flagged in the metadata) and the model directory is still written; the checkpoints (below)
stay, so that a rerun goes on.

A kill (SIGKILL, power loss) loses at most the epoch in progress: each network's state is checkpointed after every
epoch in ``<out_dir>.checkpoint/`` (``learning.checkpoint``), and a rerun with the same arguments resumes from it
(the networks already finished are not trained again) and removes it once the model is written. The model
directory itself is written atomically (``save_policy``): a killed run leaves no model, or the previous one.
"""
from __future__ import annotations

import copy
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lander_guidance.data.store import Split, read_attrs, read_split, split_checksums
from lander_guidance.learning.checkpoint import TrainingCheckpoint
from lander_guidance.learning.network import HIDDEN, OUTPUTS, ControlNetwork, normalisation
from lander_guidance.learning.policy import save_policy
from lander_sim.problems import Problem, get_problem

HOLDOUT_FRACTION = 0.05
NEAR_TARGET_RADIUS = 5.0  # tolerance units
EVAL_CHUNK = 65536


@dataclass(frozen=True, kw_only=True)
class Preset:
    """Optimiser and stopping rule; ``max_epochs`` None means until early stopping."""

    optimizer: str  # 'sgd' | 'adam'
    lr: float
    batch: int
    patience: int
    max_epochs: int | None
    momentum: float = 0.0
    schedule: str = 'constant'  # 'constant' | 'cosine'
    final_lr_fraction: float = 1.0
    min_steps_per_epoch: int = 1  # smaller batches on small data sets (batch >= 32 still)


PRESETS = {
    'paper': Preset(optimizer='sgd', lr=1e-3, momentum=0.9, batch=8, patience=5, max_epochs=None),
    'default': Preset(optimizer='adam', lr=3e-3, batch=1024, patience=10, max_epochs=100,
                      schedule='cosine', final_lr_fraction=0.01, min_steps_per_epoch=32),
    'finetune': Preset(optimizer='adam', lr=1e-3, batch=1024, patience=10, max_epochs=10,
                       schedule='cosine', final_lr_fraction=0.01, min_steps_per_epoch=32),
}
PAPER_EPOCH_CAP = 10_000


class TrainingError(ValueError):
    """Training cannot start: bad arguments or a dataset that does not fit the problem."""


@dataclass(kw_only=True)
class TrainResult:
    """Where the model went and how training went, per control."""

    out_dir: Path
    validation_mae: dict[str, float | None]  # None where training diverged
    train_time_s: dict[str, float]
    epochs: dict[str, int]
    interrupted: bool = False
    history: dict[str, dict[str, list]] = field(default_factory=dict)


def resolve_outputs(problem: Problem, output: str | dict | None) -> dict[str, str]:
    """Output activation per control: a name for all, a {control: name} dict, or None for the defaults."""
    model = problem.model
    defaults = {name: 'bounded' if math.isfinite(lo) and math.isfinite(hi) else 'linear'
                for name, lo, hi in zip(model.control_names, model.control_lower, model.control_upper)}
    if output is None:
        chosen = defaults
    elif isinstance(output, str):
        chosen = {name: output for name in model.control_names}
    else:
        unknown = set(output) - set(model.control_names)
        if unknown:
            raise TrainingError(f'no control {", ".join(sorted(unknown))} in {problem.name} '
                                f'(controls: {", ".join(model.control_names)})')
        chosen = {**defaults, **output}
    for name, value in chosen.items():
        if value not in OUTPUTS:
            raise TrainingError(f'output activation of {name} must be one of {", ".join(OUTPUTS)}, not {value!r}')
    return chosen


def train_policy(*, problem: str, data_path: str | Path, out_dir: str | Path, preset: str = 'default',
                 layers: int = 5, units: int = 32, hidden: str = 'relu', output: str | dict | None = None,
                 seed: int = 0, max_epochs: int | None = None, time_limit_s: float | None = None,
                 progress: bool = True, threads: int | None = None, near_target_weight: float = 1.0,
                 near_target_radius: float = NEAR_TARGET_RADIUS, extra_data: tuple[str | Path, ...] = (),
                 init_model: str | Path | None = None, aggregated_weight: float = 1.0) -> TrainResult:
    """Train the networks of all controls of ``problem`` on ``data_path``; write the model to ``out_dir``.

    ``layers`` hidden layers of ``units`` units; ``max_epochs`` and ``time_limit_s`` (seconds, per
    network) cap the preset's budget. ``threads``: torch CPU threads (default min(2, cores)).
    ``near_target_weight``: the loss weight of the pairs whose state lies within ``near_target_radius``
    tolerance units of the target (``Problem.tolerance_units_distance``; the others weigh 1). The optimal
    trajectories spend little time there (a few pairs in a thousand), yet that is where the hover or the
    touchdown is decided. ``extra_data``: more datasets of the problem whose train splits are fitted too.
    ``init_model``: a model directory of the problem to train on from (its architecture, activations and
    normalisation are kept; ``layers``, ``units``, ``hidden`` and ``output`` are then ignored).
    ``aggregated_weight``: the loss weight of the pairs of the dataset's aggregated groups.
    """
    if preset not in PRESETS:
        raise TrainingError(f'unknown preset {preset!r}; known: {", ".join(PRESETS)}')
    if hidden not in HIDDEN:
        raise TrainingError(f'hidden activation must be one of {", ".join(HIDDEN)}, not {hidden!r}')
    if layers < 1 or units < 1:
        raise TrainingError('layers and units must be >= 1')
    if max_epochs is not None and max_epochs < 1:
        raise TrainingError('max_epochs must be >= 1')
    if time_limit_s is not None and not time_limit_s > 0:
        raise TrainingError('time_limit_s must be > 0')
    if not (math.isfinite(near_target_weight) and near_target_weight > 0 and near_target_radius > 0):
        raise TrainingError('near_target_weight and near_target_radius must be positive and finite')
    if not (math.isfinite(aggregated_weight) and aggregated_weight > 0):
        raise TrainingError('aggregated_weight must be positive and finite')
    try:
        prob = get_problem(problem)
    except ValueError as error:
        raise TrainingError(str(error)) from None
    init_specs = _initial_networks(prob, init_model) if init_model is not None else None
    if init_specs is not None:
        layers, units, hidden = len(init_specs[0]['weights']) - 1, init_specs[0]['weights'][0].shape[1], \
            init_specs[0]['hidden']
        output = {spec['name']: spec['output'] for spec in init_specs}
    outputs = resolve_outputs(prob, output)
    settings = PRESETS[preset]
    epoch_cap = max_epochs if max_epochs is not None else (settings.max_epochs or PAPER_EPOCH_CAP)
    torch.set_num_threads(threads or max(1, min(2, os.cpu_count() or 1)))

    data_path = Path(data_path)
    data = load_training_data(prob, data_path, seed=seed, extra_paths=tuple(Path(p) for p in extra_data))
    if near_target_weight != 1.0 or (aggregated_weight != 1.0 and data['fit_aggregated'].any()):
        for part in ('fit', 'hold'):
            near = prob.tolerance_units_distance(data[f'{part}_x']) < near_target_radius
            data[f'{part}_w'] = (np.where(near, near_target_weight, 1.0)
                                 * np.where(data[f'{part}_aggregated'], aggregated_weight, 1.0))
        if near_target_weight != 1.0:
            data['record']['n_fit_pairs_near_target'] = int(np.sum(
                prob.tolerance_units_distance(data['fit_x']) < near_target_radius))
    model = prob.model
    hyperparameters = {'layers': layers, 'units': units, 'hidden': hidden, 'output': outputs,
                       'seed': seed, 'max_epochs': epoch_cap, 'time_limit_s': time_limit_s,
                       'near_target_weight': near_target_weight, 'near_target_radius': near_target_radius,
                       'aggregated_weight': aggregated_weight, 'holdout_fraction': HOLDOUT_FRACTION,
                       'init_model': None if init_model is None else str(init_model)}
    checkpoint = TrainingCheckpoint(out_dir=out_dir, run={
        'problem': prob.name, 'preset': preset, 'hyperparameters': hyperparameters,
        'data': [str(Path(p).resolve()) for p in (data_path, *extra_data)], 'sha256': data['record'].get('sha256')})
    specs, histories, times, epochs, maes, runs = [], {}, {}, {}, {}, {}
    interrupted = False
    for index, name in enumerate(model.control_names):
        initial = init_specs[index] if init_specs is not None else None
        if interrupted:
            net = new_control_network(problem=prob, data=data, index=index, layers=layers, units=units,
                                      hidden=hidden, output=outputs[name], generator=_generator(seed, index),
                                      initial=initial)
            histories[name], times[name], epochs[name] = _empty_history(), 0.0, 0
            runs[name] = {'best_epoch': 0, 'batch': None, 'resumed_from_epoch': 0}
        else:
            net, record = fit_control(problem=prob, data=data, index=index, layers=layers, units=units,
                                      hidden=hidden, output=outputs[name], settings=settings, epoch_cap=epoch_cap,
                                      time_limit_s=time_limit_s, seed=seed, progress=progress, initial=initial,
                                      checkpoint=checkpoint)
            interrupted = record['interrupted']
            histories[name], times[name], epochs[name] = record['history'], record['time_s'], record['epochs']
            runs[name] = {'best_epoch': record['best_epoch'], 'batch': record['batch'],
                          'resumed_from_epoch': record['resumed_from_epoch']}
        maes[name] = _json_number(validation_mae(net, data['val_x'], data['val_u'][:, index], net.bounds))
        specs.append(net.to_spec())

    metadata = {
        'created': datetime.now(timezone.utc).isoformat(timespec='seconds'),
        'data': data['record'],
        'training': {
            'preset': preset, 'optimizer': asdict(settings),
            'hyperparameters': hyperparameters,
            'loss': 'mean squared error of the normalised target' + (
                '' if near_target_weight == 1.0 else ', weighted near the target'),
            'torch_version': torch.__version__, 'threads': torch.get_num_threads(),
        },
        'validation_mae': maes,
        'train_time_s': times,
        'epochs': epochs,
        'best_epoch': {name: run['best_epoch'] for name, run in runs.items()},
        'batch': {name: run['batch'] for name, run in runs.items()},
        'resumed_from_epoch': {name: run['resumed_from_epoch'] for name, run in runs.items()},
        'trained': {name: epochs[name] > 0 for name in model.control_names},
        'interrupted': interrupted,
        'history': histories,
    }
    out_dir = save_policy(out_dir, problem=prob.name, state_columns=model.state_names, networks=specs,
                          metadata=metadata)
    if not interrupted:  # after Ctrl-C the checkpoints stay: a rerun goes on from them
        checkpoint.remove()
    return TrainResult(out_dir=out_dir, validation_mae=maes, train_time_s=times, epochs=epochs,
                       interrupted=interrupted, history=histories)


def _initial_networks(problem: Problem, path: str | Path) -> list[dict]:
    """The network entries of the model at ``path``, checked to be one of ``problem`` with its controls in order."""
    from lander_guidance.learning.policy import load_policy

    try:
        policy = load_policy(path)
    except ValueError as error:
        raise TrainingError(f'initial model: {error}') from None
    if policy.problem != problem.name or policy.control_names != problem.model.control_names:
        raise TrainingError(f'{path}: a model of {policy.problem} ({", ".join(policy.control_names)}), '
                            f'not of {problem.name}')
    sizes = {tuple(spec['layer_sizes'][1:-1]) for spec in policy.networks}
    if len(sizes) != 1 or len(set(next(iter(sizes)))) != 1 or len({s['hidden'] for s in policy.networks}) != 1:
        raise TrainingError(f'{path}: training on needs networks with equal hidden layers and activation')
    return policy.networks


def new_control_network(*, problem: Problem, data: dict, index: int, layers: int, units: int, hidden: str,
                        output: str, generator: torch.Generator, initial: dict | None = None) -> ControlNetwork:
    """The untrained network of control ``index``: normalised on ``data['fit_x']``/``data['fit_u']``,
    Xavier weights drawn from ``generator``; with ``initial`` (a policy's network entry) that network, its
    weights and normalisation."""
    if initial is not None:
        return ControlNetwork.from_spec(initial)
    model = problem.model
    bounds = (float(model.control_lower[index]), float(model.control_upper[index]))
    norm = normalisation(states=data['fit_x'], control=data['fit_u'][:, index], output=output, bounds=bounds)
    net = ControlNetwork(name=model.control_names[index], n_inputs=model.n_state, layers=layers, units=units,
                         hidden=hidden, output=output, **norm)
    net.reset_parameters(generator)
    return net


def _generator(seed: int, index: int) -> torch.Generator:
    """The random stream of control ``index``'s network: its initial weights, then its shuffles."""
    return torch.Generator().manual_seed(seed * 1000 + index)


def fit_control(*, problem: Problem, data: dict, index: int, layers: int, units: int, hidden: str, output: str,
                settings: Preset, epoch_cap: int, time_limit_s: float | None, seed: int,
                progress: bool, initial: dict | None = None,
                checkpoint: TrainingCheckpoint | None = None) -> tuple[ControlNetwork, dict]:
    """Train the network of control ``index`` on ``data`` (the arrays of :func:`load_training_data`).

    One generator (``_generator(seed, index)``) draws the initial weights and then the shuffles.
    Returns the network (best held-out weights) and its record: history, time_s, epochs, best_epoch,
    batch, interrupted, resumed_from_epoch; the history's per-epoch validation MAE is taken on ``data['val_x']``.
    ``checkpoint``: where its state is saved after each epoch, and resumed from.
    """
    generator = _generator(seed, index)
    net = new_control_network(problem=problem, data=data, index=index, layers=layers, units=units, hidden=hidden,
                              output=output, generator=generator, initial=initial)
    record = _fit(net, data, index, settings, epoch_cap=epoch_cap, time_limit_s=time_limit_s, generator=generator,
                  progress=progress, checkpoint=checkpoint)
    return net, record


def load_training_data(problem: Problem, path: Path, *, seed: int, train_trajectories: int | None = None,
                       extra_paths: tuple[Path, ...] = ()) -> dict:
    """Fit/held-out/validation arrays and the dataset record for the metadata.

    ``train_trajectories``: fit on that many whole trajectories of the train split, drawn at random
    (seeded), instead of all of them. ``extra_paths``: datasets of the same problem whose train splits
    are added to that of ``path`` (e.g. walks from a wider area); the validation split is always that of
    ``path``, used whole. The aggregated groups of ``path`` (``data.store.aggregated_groups``) are fitted too:
    ``fit_aggregated``/``hold_aggregated`` mark their pairs.
    """
    from lander_guidance.data.store import aggregated_groups

    train, splits, sha, attrs = _checked_train_split(problem, Path(path))
    extras = {}

    def joined(first: Split, more: Split) -> Split:
        offset = int(first.trajectory.max()) + 1
        return Split(state=np.concatenate([first.state, more.state]),
                     control=np.concatenate([first.control, more.control]),
                     time=np.concatenate([first.time, more.time]),
                     trajectory=np.concatenate([first.trajectory, more.trajectory + offset]))

    for extra in extra_paths:
        more, _, more_sha, _ = _checked_train_split(problem, Path(extra))
        train = joined(train, more)
        extras[str(extra)] = more_sha.get('train', '')
    aggregated_from = train.n_pairs  # pairs from here on are on-policy data
    groups = aggregated_groups(path)
    for name in groups:
        train = joined(train, read_split(path, name))
    rng = np.random.default_rng(seed)
    trajectories = np.unique(train.trajectory)
    if train_trajectories is not None:
        if not 1 <= train_trajectories <= len(trajectories):
            raise TrainingError(f'{path}: {train_trajectories} training trajectories asked for, the train split '
                                f'has {len(trajectories)}')
        if train_trajectories < len(trajectories):
            trajectories = np.sort(rng.choice(trajectories, size=train_trajectories, replace=False))
            keep = np.isin(train.trajectory, trajectories)
            aggregated_from = int(np.sum(keep[:aggregated_from]))
            train = Split(state=train.state[keep], control=train.control[keep], time=train.time[keep],
                          trajectory=train.trajectory[keep])
    if len(trajectories) >= 20:
        held = rng.choice(trajectories, size=max(1, round(HOLDOUT_FRACTION * len(trajectories))), replace=False)
        hold = np.isin(train.trajectory, held)
        holdout_by = 'trajectories'
    else:
        hold = np.zeros(train.n_pairs, dtype=bool)
        hold[rng.choice(train.n_pairs, size=max(1, round(HOLDOUT_FRACTION * train.n_pairs)), replace=False)] = True
        holdout_by = 'pairs'
    aggregated = np.arange(train.n_pairs) >= aggregated_from
    out = {'fit_x': train.state[~hold], 'fit_u': train.control[~hold],
           'hold_x': train.state[hold], 'hold_u': train.control[hold],
           'fit_aggregated': aggregated[~hold], 'hold_aggregated': aggregated[hold]}
    if 'validation' in splits:
        validation = read_split(path, 'validation')
        out['val_x'], out['val_u'], source = validation.state, validation.control, 'validation'
    else:
        out['val_x'], out['val_u'], source = out['hold_x'], out['hold_u'], 'holdout'
    out['record'] = {
        'path': str(path), 'sha256': sha, 'problem': attrs.get('problem'),
        'code_version': attrs.get('code_version'), 'seed': attrs.get('seed'),
        'n_fit_pairs': int((~hold).sum()), 'n_holdout_pairs': int(hold.sum()), 'holdout_by': holdout_by,
        'n_validation_pairs': int(len(out['val_x'])), 'validation_source': source,
        'n_train_trajectories': int(len(trajectories)),
        **({'extra_train_data': extras} if extras else {}),
        **({'aggregated_groups': {name: {'sha256': group.get('sha256'), 'n_pairs': group.get('n_pairs')}
                                  for name, group in groups.items()},
            'n_aggregated_pairs': int(aggregated.sum())} if groups else {}),
    }
    return out


def _checked_train_split(problem: Problem, path: Path) -> tuple[Split, list[str], dict[str, str], dict]:
    """The train split of the dataset at ``path`` (checked against ``problem``), its split names, checksums
    and attributes."""
    attrs = read_attrs(path)  # DatasetError (a ValueError) for a missing or foreign file
    model = problem.model
    if attrs.get('problem') != problem.name:
        raise TrainingError(f'{path}: dataset of problem {attrs.get("problem")!r}, not {problem.name!r}')
    for key, expected in (('state_columns', model.state_names), ('control_columns', model.control_names)):
        if key in attrs and list(attrs[key]) != list(expected):
            raise TrainingError(f'{path}: {key} {list(attrs[key])} do not match {problem.name} {list(expected)}')
    sha = split_checksums(path)  # through the dataset reader: the file's own checksum checked first
    splits = list(sha)
    train = read_split(path, 'train')
    if train.n_pairs < 2:
        raise TrainingError(f'{path}: the train split has {train.n_pairs} pairs')
    if train.state.shape[1] != model.n_state or train.control.shape[1] != model.n_control:
        raise TrainingError(f'{path}: arrays of shape {train.state.shape}/{train.control.shape} do not fit '
                            f'{problem.name} ({model.n_state} states, {model.n_control} controls)')
    return train, splits, sha, attrs


def _empty_history() -> dict[str, list]:
    return {'epoch': [], 'train_loss': [], 'holdout_loss': [], 'validation_mae': [], 'lr': [], 'time_s': []}


def _fit(net: ControlNetwork, data: dict, index: int, settings: Preset, *, epoch_cap: int,
         time_limit_s: float | None, generator: torch.Generator, progress: bool,
         checkpoint: TrainingCheckpoint | None = None) -> dict:
    """Train ``net`` in place (best held-out weights restored); history, wall time, epochs, interrupted.
    With ``checkpoint``: resumed from its last epoch of this network, and saved after every epoch."""
    start = time.perf_counter()
    with torch.no_grad():
        x = net.normalise_input(torch.as_tensor(data['fit_x'])).float()
        y = net.target(torch.as_tensor(data['fit_u'][:, index])).float()
        hx = net.normalise_input(torch.as_tensor(data['hold_x'])).float()
        hy = net.target(torch.as_tensor(data['hold_u'][:, index])).float()
        w = torch.as_tensor(data['fit_w']).float() if 'fit_w' in data else None
        hw = torch.as_tensor(data['hold_w']).float() if 'hold_w' in data else None
    bounds = net.bounds
    if settings.optimizer == 'sgd':
        opt = torch.optim.SGD(net.parameters(), lr=settings.lr, momentum=settings.momentum)
    else:
        opt = torch.optim.Adam(net.parameters(), lr=settings.lr)
    n = x.shape[0]
    batch = max(1, min(settings.batch, max(32, n // settings.min_steps_per_epoch)))
    steps_per_epoch = max(1, math.ceil(n / batch))
    total_steps = steps_per_epoch * epoch_cap
    history = _empty_history()
    best_loss, best_state, best_epoch, step, epoch = math.inf, copy.deepcopy(net.state_dict()), 0, 0, 0
    interrupted = finished = False
    saved = checkpoint.load(net.name) if checkpoint is not None else None
    if saved is not None:
        net.load_state_dict(saved['net'])
        opt.load_state_dict(saved['optimizer'])
        generator.set_state(saved['generator'])
        history, best_loss, best_state = saved['history'], saved['best_loss'], saved['best_state']
        best_epoch, step, epoch, finished = saved['best_epoch'], saved['step'], saved['epoch'], saved['finished']
        start -= saved['time_s']
    resumed_from = epoch
    bar = tqdm(total=epoch_cap, initial=epoch, desc=net.name, unit='epoch', file=sys.stderr, disable=not progress,
               leave=True)
    try:
        while epoch < epoch_cap and not finished:
            net.train()
            perm = torch.randperm(n, generator=generator)
            xs, ys = x[perm], y[perm]
            ws = w[perm] if w is not None else None
            total, lr = 0.0, settings.lr
            for i in range(0, n, batch):
                if settings.schedule == 'cosine':
                    done = step / total_steps
                    if time_limit_s is not None:
                        done = max(done, (time.perf_counter() - start) / time_limit_s)
                    lr = settings.lr * _cosine(min(done, 1.0), settings.final_lr_fraction)
                    for group in opt.param_groups:
                        group['lr'] = lr
                xb, yb = xs[i:i + batch], ys[i:i + batch]
                squared = (net.forward_normalised(xb) - yb) ** 2
                if ws is None:
                    loss = torch.mean(squared)
                else:
                    wb = ws[i:i + batch]
                    loss = torch.sum(wb * squared) / torch.sum(wb)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * xb.shape[0]
                step += 1
                if time_limit_s is not None and time.perf_counter() - start > time_limit_s:
                    break
            epoch += 1
            net.eval()
            holdout = _mse(net, hx, hy, hw)
            mae = validation_mae(net, data['val_x'], data['val_u'][:, index], bounds)
            for key, value in (('epoch', epoch), ('train_loss', total / n), ('holdout_loss', holdout),
                               ('validation_mae', mae), ('lr', lr), ('time_s', time.perf_counter() - start)):
                history[key].append(_json_number(value))
            if holdout < best_loss:
                best_loss, best_state, best_epoch = holdout, copy.deepcopy(net.state_dict()), epoch
            bar.update(1)
            bar.set_postfix(loss=f'{holdout:.3g}', mae=f'{mae:.4g}', best=best_epoch)
            finished = (epoch - best_epoch >= settings.patience or epoch >= epoch_cap
                        or (time_limit_s is not None and time.perf_counter() - start > time_limit_s))
            if checkpoint is not None:
                checkpoint.save(net.name, {
                    'epoch': epoch, 'step': step, 'finished': finished, 'net': net.state_dict(),
                    'optimizer': opt.state_dict(), 'generator': generator.get_state(), 'history': history,
                    'best_loss': best_loss, 'best_state': best_state, 'best_epoch': best_epoch,
                    'time_s': time.perf_counter() - start})
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    net.load_state_dict(best_state)
    net.eval()
    return {'history': history, 'time_s': time.perf_counter() - start, 'epochs': len(history['epoch']),
            'best_epoch': best_epoch, 'batch': batch, 'interrupted': interrupted, 'resumed_from_epoch': resumed_from}


def _json_number(value: float) -> float | None:
    """``value`` as a float, None when not finite (diverged training), so that the metadata stays JSON."""
    value = float(value)
    return value if math.isfinite(value) else None


def _cosine(done: float, final_fraction: float) -> float:
    return final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * done))


@torch.no_grad()
def _mse(net: ControlNetwork, x_n: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None) -> float:
    """Mean squared error, weighted by ``weight`` (B,) when given."""
    if x_n.shape[0] == 0:
        return math.inf
    total = 0.0
    for i in range(0, x_n.shape[0], EVAL_CHUNK):
        squared = (net.forward_normalised(x_n[i:i + EVAL_CHUNK]) - target[i:i + EVAL_CHUNK]) ** 2
        total += float(torch.sum(squared if weight is None else weight[i:i + EVAL_CHUNK] * squared))
    return total / (x_n.shape[0] if weight is None else float(torch.sum(weight)))


@torch.no_grad()
def validation_mae(net: ControlNetwork, states: np.ndarray, control: np.ndarray, bounds: tuple[float, float]) -> float:
    """Mean |u_net - u*| in control units, the network output clipped to ``bounds``."""
    if len(states) == 0:
        return math.nan
    total = 0.0
    for i in range(0, len(states), EVAL_CHUNK):
        x = torch.as_tensor(states[i:i + EVAL_CHUNK], dtype=torch.float64)
        x_n = net.normalise_input(x).float()
        u = net.denormalise(net.forward_normalised(x_n).double()).clamp(*bounds).numpy()
        total += float(np.sum(np.abs(u - control[i:i + EVAL_CHUNK])))
    return total / len(states)
