"""Rounds of on-policy data aggregation (DAgger, Ross et al. 2011; for closed-loop optimal control of this
quadrotor landing, Zhang et al. 2022's "initial value problem enhanced sampling").

Round r (1, 2, ...) flies the model of round r - 1 (round 0: the given model) from ``flights`` starts drawn
uniformly in each evaluation area (A, and A1/A2 for the problems with a generalisation table), seeded by
``(seed, r, area)``; picks states along the flights (``picking``), solves the optimal landing from each
(``labels``), appends those trajectories to the dataset as the group ``aggregated/round_<r>`` (with the round,
the model that flew and its checksum, the seed), and trains the model of round r on from the previous weights
on the train split and every aggregated group (the ``finetune`` preset). The flights of a round are also the
evaluation of the model that flew them: success rate and optimality error. Rounds go on until the targets hold
(every flight lands, and the largest optimality error is at most ``optimality_max_target``), until ``patience``
rounds bring no progress, or for ``rounds`` rounds; the last model is then flown once more, unlabelled.

Everything lives under ``out``: ``data.h5`` (a copy of the dataset, extended round by round, each time written
then renamed), ``round_<r>/flights/*.npz`` (one file per finished flight), ``round_<r>/model``, ``final/``
(the last model's flights), ``aggregate.json`` (the request and a record per round, written then renamed) and
``model`` (the best model flown: the highest success rate, then the smallest largest optimality error). A run
killed at any point and started again with the same request continues where it stopped, and gives the same
files (the training of a round is repeated when it was cut short).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lander_guidance.aggregation.labels import run_flight
from lander_guidance.aggregation.picking import HOVER, REASONS, START, PickSettings
from lander_guidance.files import write_json
from lander_sim.problems import AREA_LEVELS, get_problem

GENERALISATION_PROBLEMS = ('quad-qc', 'ssc-moc', 'rwsc-moc')  # the paper's table beyond A
TABLE_COLUMNS = ('initial_state', 'costate0', 'final_time', 'cost', 'walk', 'step', 'tick', 'reason')


def default_areas(problem: str) -> tuple[str, ...]:
    """The evaluation areas of ``problem``: A, and A1 and A2 where the paper evaluates generalisation."""
    return ('A', 'A1', 'A2') if problem in GENERALISATION_PROBLEMS else ('A',)


@dataclass(frozen=True, kw_only=True)
class AggregateSettings:
    """What a round does: ``flights`` per round, shared evenly by ``areas``; the picking rules; ``epochs`` of
    training per round with ``aggregated_weight`` on the on-policy pairs; the targets and ``patience``."""

    flights: int = 200
    areas: tuple[str, ...] = ('A',)
    picking: PickSettings = field(default_factory=PickSettings)
    epochs: int = 4
    aggregated_weight: float = 1.0
    success_target: float = 1.0
    optimality_max_target: float = 0.05
    patience: int = 2
    arc_structures: bool = True

    def __post_init__(self) -> None:
        unknown = [a for a in self.areas if a not in AREA_LEVELS]
        if unknown or not self.areas:
            raise ValueError(f'areas must be among {", ".join(AREA_LEVELS)}, not {", ".join(self.areas) or "none"}')
        if self.flights < len(self.areas) or self.epochs < 1 or self.patience < 1:
            raise ValueError('need at least one flight per area, one epoch and a patience of one round')
        if not (self.aggregated_weight > 0.0 and 0.0 < self.success_target <= 1.0 and self.optimality_max_target > 0):
            raise ValueError('aggregated_weight and optimality_max_target must be > 0, success_target in (0, 1]')


@dataclass(kw_only=True)
class AggregateResult:
    out_dir: Path
    rounds: list[dict]
    final: dict | None
    best_model: Path
    stopped: str


def round_starts(*, problem: str, areas: tuple[str, ...], flights: int, seed: int, round_index: int
                 ) -> list[tuple[np.ndarray, int]]:
    """(initial state SI, area level) of the flights of round ``round_index``: ``flights`` shared evenly by the
    areas (the first ones take the remainder), uniform in A or in A_level less A_(level-1)."""
    from lander_guidance.evaluation.offline import draw_initial_states

    starts = []
    for k, area in enumerate(areas):
        level = AREA_LEVELS[area]
        count = flights // len(areas) + (k < flights % len(areas))
        states = draw_initial_states(problem_name=problem, n=count, area_level=level,
                                     seed=np.random.SeedSequence((seed, round_index, level)))
        starts += [(x, level) for x in states]
    return starts


def flight_stats(summaries: list[dict]) -> dict:
    """Success rate and optimality error (fractions; over the landings that succeed and whose optimal solve was
    accepted) of a set of flights, over all and per area, and what was picked and solved."""
    def stats(rows: list[dict]) -> dict:
        errors = [r['optimality_error'] for r in rows if r['success'] and r['optimality_error'] is not None]
        return {'flights': len(rows), 'success_rate': sum(r['success'] for r in rows) / len(rows) if rows else None,
                'optimality_error': float(np.mean(errors)) if errors else None,
                'optimality_error_median': float(np.median(errors)) if errors else None,
                'optimality_error_max': float(np.max(errors)) if errors else None,
                'optimal_unsolved': sum(1 for r in rows if not r['optimal_solved'])}

    levels = sorted({r['area_level'] for r in summaries})
    names = {level: name for name, level in AREA_LEVELS.items()}
    picked = {reason: sum(r['picked'].get(reason, 0) for r in summaries) for reason in REASONS
              if reason not in (HOVER, START)}
    return {**stats(summaries), 'areas': {names[level]: stats([r for r in summaries if r['area_level'] == level])
                                          for level in levels},
            'picked': picked, 'solved': sum(r['solved'] for r in summaries),
            'rejected': sum(r['rejected'] for r in summaries), 'hover_pairs': sum(r['hover_pairs'] for r in summaries),
            'flight_seconds': sum(r['seconds'] for r in summaries)}


def _flight_path(folder: Path, flight: int) -> Path:
    return folder / f'flight_{flight:05d}.npz'


def _save_flight(path: Path, result: dict) -> None:
    """A flight's arrays and summary, written then renamed (the temporary name does not match ``flight_*.npz``)."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as f:
        np.savez(f, summary=np.array(json.dumps(result['summary'])), **result['arrays'])
    os.replace(tmp, path)


def _load_summary(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as part:
        return json.loads(str(part['summary']))


def fly_round(*, problem: str, model_dir: Path, starts: list[tuple[np.ndarray, int]], folder: Path,
              settings: AggregateSettings, label: bool, backend, progress: bool, description: str) -> list[dict]:
    """Run the flights of one round (those not yet saved in ``folder``) on ``backend``; their summaries in order."""
    from tqdm import tqdm

    from lander_guidance.parallel import run_tasks

    folder.mkdir(parents=True, exist_ok=True)
    todo = [k for k in range(len(starts)) if not _flight_path(folder, k).exists()]
    tasks = ((k, {'problem_name': problem, 'model_dir': str(model_dir), 'initial_state': starts[k][0],
                  'area_level': starts[k][1], 'flight': k, 'picking': settings.picking, 'label': label,
                  'arc_structures': settings.arc_structures}) for k in todo)
    with tqdm(total=len(starts), initial=len(starts) - len(todo), desc=description, unit='flight', file=sys.stderr,
              disable=not progress) as bar:
        def saved(k: int, result: dict) -> None:
            _save_flight(_flight_path(folder, k), result)
            bar.update(1)

        run_tasks(backend=backend, function=run_flight, tasks=tasks, done=saved)
    return [_load_summary(_flight_path(folder, k)) for k in range(len(starts))]


def assemble_round(*, folder: Path, flights: int):
    """The labelled trajectories of a round's flights as one split (flight order; trajectory ids renumbered)."""
    from lander_guidance.data.store import Split

    pairs = {name: [] for name in ('state', 'control', 'time', 'trajectory')}
    table = {name: [] for name in TABLE_COLUMNS}
    taken = 0
    for k in range(flights):
        with np.load(_flight_path(folder, k), allow_pickle=False) as part:
            if 'state' not in part:
                continue
            for name in ('state', 'control', 'time'):
                pairs[name].append(part[name])
            pairs['trajectory'].append(part['trajectory'] + taken)
            for name in TABLE_COLUMNS:
                table[name].append(part[f'table_{name}'])
            taken += int(part['table_final_time'].shape[0])
    if not taken:
        return None
    split = Split(**{name: np.concatenate(values) for name, values in pairs.items()},
                  trajectories={name: np.concatenate(values) for name, values in table.items()})
    split.trajectory = split.trajectory.astype(np.int64)
    return split


def model_checksum(model_dir: Path) -> str:
    """SHA-256 of a model directory's two files."""
    import hashlib

    sha = hashlib.sha256()
    for name in ('model.json', 'weights.npz'):
        sha.update((Path(model_dir) / name).read_bytes())
    return sha.hexdigest()


def _trained(model_dir: Path) -> bool:
    """A round's model that training finished (not cut short by an interrupt)."""
    try:
        doc = json.loads((model_dir / 'model.json').read_text())
    except (OSError, ValueError):
        return False
    return not doc.get('metadata', {}).get('interrupted', True)


def _better(a: dict, b: dict | None) -> bool:
    """Whether flights ``a`` beat ``b``: a higher success rate, then a smaller largest optimality error."""
    if b is None:
        return True

    def rank(stats: dict) -> tuple[float, float]:
        worst = stats['optimality_error_max']
        return stats['success_rate'], -(worst if worst is not None else float('inf'))

    return rank(a) > rank(b)


def _copy_model(source: Path, destination: Path) -> None:
    from lander_guidance.learning.policy import replace_directory

    tmp = Path(tempfile.mkdtemp(prefix=f'.{destination.name}.', suffix='.tmp', dir=destination.parent))
    shutil.copytree(source, tmp, dirs_exist_ok=True)
    replace_directory(tmp, destination)


def aggregate(*, problem: str, model_dir: str | Path, data_path: str | Path, rounds: int, out_dir: str | Path,
              seed: int = 0, settings: AggregateSettings | None = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True, threads: int | None = None) -> AggregateResult:
    """Run up to ``rounds`` rounds of aggregation for ``problem`` from the model ``model_dir`` and the dataset
    ``data_path`` into ``out_dir`` (resumable; see the module). Flights run on ``workers`` local processes (default:
    all cores) or, with ``scheduler``, on that Dask cluster; training uses ``threads`` CPU threads. ValueError for
    a bad request, a foreign dataset or model, or an ``out_dir`` that holds another request."""
    from lander_guidance.data.store import aggregated_groups, append_group, read_attrs
    from lander_guidance.learning.policy import load_policy
    from lander_guidance.learning.train import train_policy
    from lander_guidance.parallel import open_backend
    from lander_guidance.version import code_version

    get_problem(problem)
    settings = settings or AggregateSettings(areas=default_areas(problem))
    if rounds < 1:
        raise ValueError('rounds must be >= 1')
    model_dir, data_path, out = Path(model_dir).resolve(), Path(data_path).resolve(), Path(out_dir)
    if load_policy(model_dir).problem != problem:
        raise ValueError(f'{model_dir}: not a model of {problem}')
    if read_attrs(data_path).get('problem') != problem:
        raise ValueError(f'{data_path}: not a dataset of {problem}')
    request = {'problem': problem, 'model': str(model_dir), 'data': str(data_path), 'seed': seed,
               'settings': json.loads(json.dumps(asdict(settings)))}
    record_path = out / 'aggregate.json'
    state = {'request': request, 'rounds': [], 'final': None}
    if record_path.exists():
        state = json.loads(record_path.read_text())
        if state['request'] != request:
            raise ValueError(f'{out} holds another aggregation ({json.dumps(state["request"])}); remove it or '
                             'ask for the same problem, model, data, seed and settings')
    out.mkdir(parents=True, exist_ok=True)
    dataset = out / 'data.h5'
    if not dataset.exists():
        tmp = dataset.with_name(dataset.name + '.tmp')
        shutil.copyfile(data_path, tmp)
        os.replace(tmp, dataset)
    write_json(record_path, state)
    backend = open_backend(workers=workers, scheduler=scheduler)
    failed = True
    stopped = f'{rounds} rounds'
    try:
        best = None
        for record in state['rounds']:
            if _better(record['flights'], best['flights'] if best else None):
                best = record
        stalled = 0
        start_round = len(state['rounds']) + 1
        if state['rounds'] and state['rounds'][-1].get('stopped'):
            stopped = state['rounds'][-1]['stopped']
            start_round = rounds + 1
        for r in range(start_round, rounds + 1):
            flown_by = model_dir if r == 1 else out / f'round_{r - 1:03d}' / 'model'
            folder = out / f'round_{r:03d}'
            started = time.perf_counter()
            starts = round_starts(problem=problem, areas=settings.areas, flights=settings.flights, seed=seed,
                                  round_index=r)
            summaries = fly_round(problem=problem, model_dir=flown_by, starts=starts, folder=folder / 'flights',
                                  settings=settings, label=True, backend=backend, progress=progress,
                                  description=f'{problem} round {r}')
            stats = flight_stats(summaries)
            record = {'round': r, 'model': str(flown_by), 'model_sha256': model_checksum(flown_by),
                      'flights': stats, 'label_seconds': time.perf_counter() - started}
            improved = _better(stats, best['flights'] if best else None)
            if improved:
                best = record
            stalled = 0 if improved else stalled + 1
            if _holds(stats, settings):
                record['stopped'] = stopped = f'targets hold after round {r - 1}'
            elif stalled >= settings.patience:
                record['stopped'] = stopped = f'no progress in {stalled} rounds'
            if 'stopped' not in record:
                group = f'round_{r:03d}'
                split = assemble_round(folder=folder / 'flights', flights=len(starts))
                if split is not None and f'aggregated/{group}' not in aggregated_groups(dataset):
                    append_group(dataset, name=group, split=split, attrs={
                        'round': r, 'model': str(flown_by), 'model_sha256': record['model_sha256'], 'seed': seed,
                        'areas': list(settings.areas), 'flights': len(starts), 'reasons': list(REASONS),
                        'picking': asdict(settings.picking), 'code_version': code_version()})
                trained_at = time.perf_counter()
                model_out = folder / 'model'
                if not _trained(model_out):
                    train_policy(problem=problem, data_path=dataset, out_dir=model_out, preset='finetune',
                                 init_model=flown_by, max_epochs=settings.epochs, seed=seed, progress=progress,
                                 threads=threads, aggregated_weight=settings.aggregated_weight)
                record['train_seconds'] = time.perf_counter() - trained_at
                record['trajectories_added'] = 0 if split is None else split.n_trajectories
                record['pairs_added'] = 0 if split is None else split.n_pairs
            state['rounds'].append(record)
            write_json(record_path, state)
            _report(record, progress)
            if 'stopped' in record:
                break
        last = state['rounds'][-1]
        final_model = out / f'round_{last["round"]:03d}' / 'model'
        if 'stopped' not in last and state['final'] is None:
            starts = round_starts(problem=problem, areas=settings.areas, flights=settings.flights, seed=seed,
                                  round_index=last['round'] + 1)
            summaries = fly_round(problem=problem, model_dir=final_model, starts=starts, folder=out / 'final',
                                  settings=settings, label=False, backend=backend, progress=progress,
                                  description=f'{problem} final flights')
            state['final'] = {'model': str(final_model), 'model_sha256': model_checksum(final_model),
                              'flights': flight_stats(summaries)}
            write_json(record_path, state)
            _report(state['final'], progress)
        if state['final'] is not None and _better(state['final']['flights'], best['flights']):
            best = state['final']
        failed = False
    finally:
        backend.close(failed=failed)
    _copy_model(Path(best['model']), out / 'model')
    return AggregateResult(out_dir=out, rounds=state['rounds'], final=state['final'], best_model=Path(best['model']),
                           stopped=stopped)


def _holds(stats: dict, settings: AggregateSettings) -> bool:
    worst = stats['optimality_error_max']
    return (stats['success_rate'] >= settings.success_target and worst is not None
            and worst <= settings.optimality_max_target)


def _report(record: dict, progress: bool) -> None:
    if not progress:
        return
    s = record['flights']
    head = f'round {record["round"]}' if 'round' in record else 'final'
    opt = '-' if s['optimality_error'] is None else f'{100 * s["optimality_error"]:.2f} % (max {100 * s["optimality_error_max"]:.2f} %)'
    print(f'{head}: {s["flights"]} flights by {record["model"]}: success {100 * s["success_rate"]:.1f} %, '
          f'optimality {opt}; picked {sum(s["picked"].values())} {s["picked"]}, solved {s["solved"]}, '
          f'rejected {s["rejected"]}, hover pairs {s["hover_pairs"]}', file=sys.stderr)
