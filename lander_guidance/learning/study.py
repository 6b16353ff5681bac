"""The paper's architecture study: validation MAE of one control's network across activations and sizes.

Two tables of the paper ("Neuron type: non-linearity selection" and "Depth of the network"), for the
same four controls: SSC-MOC u2, QUAD-QC u2, RWSC-MOC u1 and RWSC-MOC u2.

- ``nonlinearity``: 5 × 32 networks, hidden/output activations tanh-tanh, tanh-linear, tanh-bounded,
  ReLU-tanh, ReLU-linear, ReLU-bounded, and beyond the paper softplus-tanh, softplus-linear and
  softplus-bounded (softplus(z) = log(1 + e^z): Tailor & Izzo 2019 found smoother controls with it).
- ``depth``: ReLU hidden units and the output the paper settles on (bounded for the saturated profiles,
  QUAD-QC u2 and RWSC-MOC u1; tanh for the others), for 2×256, 2×512, 3×16, 3×32, 3×64, 4×16, 4×32,
  5×16 and 5×32. Its 5 × 32 cells are the nonlinearity table's ReLU-bounded and ReLU-tanh cells.

"L × U" is the paper's notation, and its L counts the output layer: L − 1 hidden layers of U units.
The paper's parameter counts say so (5 × 32 has 3,393 weights with 5 inputs: four hidden layers of 32,
see :func:`parameter_count`), as does "shallow networks with 512 units in the hidden layer" for 2 × 512.
(``lander train --layers`` counts hidden layers only.)

Every cell is one network trained under the same :class:`StudyBudget` (a random subset of the train
split's trajectories, an epoch cap, the training preset, a seed); its MAE is in control units on the
whole validation split, the prediction clipped to the control bounds (as ``lander train`` reports it).
A cell's result is kept in ``<out>/cells/<cell>.json`` (written, then renamed) with its budget, so an
interrupted study resumes with the cells not yet done, and a cell trained under another budget is
trained again. The cell in training is checkpointed after every epoch in ``<out>/cells/<cell>.checkpoint/``
(``learning.checkpoint``; removed once its record is written): a study killed even by SIGKILL loses at most the
epoch in progress, and the resumed cell ends with the record of an uninterrupted one (but its time).
"""
from __future__ import annotations

import json
import math
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from lander_guidance.files import write_json
from lander_guidance.parallel import process_pool

TABLES = ('nonlinearity', 'depth')
STUDY_CONTROLS = (('ssc-moc', 'u2'), ('quad-qc', 'u2'), ('rwsc-moc', 'u1'), ('rwsc-moc', 'u2'))
ACTIVATION_PAIRS = (('tanh', 'tanh'), ('tanh', 'linear'), ('tanh', 'bounded'),
                    ('relu', 'tanh'), ('relu', 'linear'), ('relu', 'bounded'),
                    ('softplus', 'tanh'), ('softplus', 'linear'), ('softplus', 'bounded'))
HIDDEN_LETTERS = {'tanh': 't', 'relu': 'R', 'softplus': 's'}  # the tables' column names: hidden-output
ARCHITECTURES = ((2, 256), (2, 512), (3, 16), (3, 32), (3, 64), (4, 16), (4, 32), (5, 16), (5, 32))
DEPTH_OUTPUT = {('ssc-moc', 'u2'): 'tanh', ('quad-qc', 'u2'): 'bounded',
                ('rwsc-moc', 'u1'): 'bounded', ('rwsc-moc', 'u2'): 'tanh'}
# controls the paper gives in SI units: (model parameter that scales ours to them, unit); RWSC-MOC u1 is our
# thrust fraction of c1, the paper's MAE is in newtons
PAPER_UNITS = {('rwsc-moc', 'u1'): ('c1_N', 'N')}
VALIDATION_HISTORY_PAIRS = 100_000  # the per-epoch MAE of the history on a fixed subsample; the final on all

# The paper's tables (MAE in control units; RWSC-MOC u1 in N), its six activation pairs (it has no softplus
# cells). The depth table's "#weights" column is the paper's own count; ours (weights and biases of our
# layers) is printed beside it.
PAPER_NONLINEARITY = {
    ('ssc-moc', 'u2'): (0.0257, 0.0339, 0.0382, 0.0227, 0.0260, 0.0259),
    ('quad-qc', 'u2'): (0.0697, 0.0537, 0.0668, 0.0345, 0.0371, 0.0321),
    ('rwsc-moc', 'u1'): (651.5, 887.9, 646.6, 458.3, 671.4, 304.8),
    ('rwsc-moc', 'u2'): (0.000934, 0.000981, 0.000952, 0.00114, 0.00105, 0.00108),
}
PAPER_DEPTH = {  # (layers, units): (paper's #weights, MAE of QUAD-QC u2, SSC-MOC u2, RWSC-MOC u1, RWSC-MOC u2)
    (2, 256): (1793, 0.0580, 0.0357, 752.4, 0.00188),
    (2, 512): (3585, 0.0577, 0.0297, 618.1, 0.00150),
    (3, 16): (385, 0.0625, 0.0341, 677.4, 0.00201),
    (3, 32): (1281, 0.0524, 0.0330, 551.1, 0.00138),
    (3, 64): (4609, 0.0436, 0.0257, 497.2, 0.00123),
    (4, 16): (657, 0.0503, 0.0271, 568.8, 0.00161),
    (4, 32): (2337, 0.0480, 0.0250, 592.0, 0.00121),
    (5, 16): (929, 0.0475, 0.0208, 474.8, 0.00148),
    (5, 32): (3393, 0.0321, 0.0227, 304.8, 0.00114),
}
DEPTH_COLUMNS = (('quad-qc', 'u2'), ('ssc-moc', 'u2'), ('rwsc-moc', 'u1'), ('rwsc-moc', 'u2'))


class StudyError(ValueError):
    """The study cannot run: unknown table, missing dataset, bad budget."""


@dataclass(frozen=True, kw_only=True)
class StudyCell:
    """One network of the study: a control of a problem, its size and activations."""

    problem: str
    control: str
    hidden_layers: int
    units: int
    hidden: str
    output: str

    @property
    def name(self) -> str:
        return (f'{self.problem}_{self.control}_{self.hidden_layers}h{self.units}_{self.hidden}-{self.output}'
                .replace('-', '_'))


@dataclass(frozen=True, kw_only=True)
class StudyBudget:
    """What every cell is trained with: ``train_trajectories`` random trajectories of the train split,
    at most ``max_epochs`` epochs of ``preset``, seed ``seed``."""

    train_trajectories: int
    max_epochs: int
    preset: str = 'default'
    seed: int = 0


def study_cells(table: str) -> list[StudyCell]:
    """The cells of one table, in table order."""
    if table == 'nonlinearity':
        return [StudyCell(problem=p, control=c, hidden_layers=5 - 1, units=32, hidden=h, output=o)
                for p, c in STUDY_CONTROLS for h, o in ACTIVATION_PAIRS]
    if table == 'depth':
        return [StudyCell(problem=p, control=c, hidden_layers=layers - 1, units=units, hidden='relu',
                          output=DEPTH_OUTPUT[p, c])
                for layers, units in ARCHITECTURES for p, c in DEPTH_COLUMNS]
    raise StudyError(f'unknown table {table!r}; known: {", ".join(TABLES)}')


def parameter_count(*, n_inputs: int, hidden_layers: int, units: int) -> int:
    """Weights and biases of a network of ``hidden_layers`` layers of ``units`` units and one output."""
    return n_inputs * units + units + (hidden_layers - 1) * (units * units + units) + units + 1


def dataset_path(data_dir: str | Path, problem: str) -> Path:
    """The paper-scale dataset of ``problem`` in ``data_dir``: ``<slug>.h5`` (e.g. ``quad_qc.h5``)."""
    from lander_sim.problems import get_problem

    return Path(data_dir) / f'{get_problem(problem).slug}.h5'


_DATA_CACHE: dict[tuple, dict] = {}


def _cell_data(*, path: Path, problem: str, budget: StudyBudget) -> dict:
    """The fit/held-out/validation arrays of ``problem`` under ``budget``, loaded once per process."""
    from lander_guidance.learning.train import load_training_data
    from lander_sim.problems import get_problem

    key = (str(path), problem, budget.train_trajectories, budget.seed)
    if key not in _DATA_CACHE:
        data = load_training_data(get_problem(problem), path, seed=budget.seed,
                                  train_trajectories=budget.train_trajectories)
        rng = np.random.default_rng(budget.seed)
        n_val = len(data['val_x'])
        pick = np.sort(rng.choice(n_val, size=min(n_val, VALIDATION_HISTORY_PAIRS), replace=False))
        data['history_val_x'], data['history_val_u'] = data['val_x'][pick], data['val_u'][pick]
        _DATA_CACHE[key] = data
    return _DATA_CACHE[key]


def train_cell(*, cell: StudyCell, data_path: str | Path, budget: StudyBudget, threads: int = 1,
               checkpoint_beside: str | Path | None = None) -> dict:
    """Train the network of ``cell`` under ``budget``; its record (MAE, epochs, time, parameter count, the epoch it
    resumed from). ``checkpoint_beside``: checkpoint every epoch in ``<checkpoint_beside>.checkpoint`` and resume
    from there (a checkpoint of another budget or dataset is removed and the cell trained afresh)."""
    return fit_cell(cell=cell, data_path=data_path, budget=budget, threads=threads,
                    checkpoint_beside=checkpoint_beside)[1]


def fit_cell(*, cell: StudyCell, data_path: str | Path, budget: StudyBudget, threads: int = 1,
             checkpoint_beside: str | Path | None = None):
    """:func:`train_cell`, and the trained network with its record: ``(ControlNetwork, record)``, for measurements
    of a cell beyond its MAE (e.g. ``bench/control_smoothness.py``)."""
    import torch

    from lander_guidance.learning.checkpoint import CheckpointError, TrainingCheckpoint, remove_checkpoint
    from lander_guidance.learning.train import PRESETS, fit_control, validation_mae
    from lander_sim.problems import get_problem

    torch.set_num_threads(threads)
    problem = get_problem(cell.problem)
    model = problem.model
    if cell.control not in model.control_names:
        raise StudyError(f'{cell.problem} has no control {cell.control!r}')
    index = model.control_names.index(cell.control)
    data = _cell_data(path=Path(data_path), problem=cell.problem, budget=budget)
    fit_data = {**data, 'val_x': data['history_val_x'], 'val_u': data['history_val_u']}
    checkpoint = None
    if checkpoint_beside is not None:
        run = {'cell': asdict(cell), 'budget': asdict(budget), 'data_sha256': data['record']['sha256']}
        try:
            checkpoint = TrainingCheckpoint(out_dir=checkpoint_beside, run=run)
        except CheckpointError:
            remove_checkpoint(checkpoint_beside)  # another budget's or dataset's: trained afresh
            checkpoint = TrainingCheckpoint(out_dir=checkpoint_beside, run=run)
    net, record = fit_control(problem=problem, data=fit_data, index=index, layers=cell.hidden_layers, units=cell.units,
                              hidden=cell.hidden, output=cell.output, settings=PRESETS[budget.preset],
                              epoch_cap=budget.max_epochs, time_limit_s=None, seed=budget.seed, progress=False,
                              checkpoint=checkpoint)
    if record['interrupted']:
        raise KeyboardInterrupt
    mae = validation_mae(net, data['val_x'], data['val_u'][:, index], net.bounds)
    return net, {
        'cell': asdict(cell), 'budget': asdict(budget),
        'validation_mae': float(mae) if math.isfinite(mae) else None,
        'epochs': record['epochs'], 'best_epoch': record['best_epoch'], 'train_time_s': record['time_s'],
        'parameters': parameter_count(n_inputs=model.n_state, hidden_layers=cell.hidden_layers, units=cell.units),
        'n_fit_pairs': data['record']['n_fit_pairs'], 'n_validation_pairs': data['record']['n_validation_pairs'],
        'data_sha256': data['record']['sha256'], 'threads': threads,
        'resumed_from_epoch': record['resumed_from_epoch'],
    }


def _run_cell(args: tuple[StudyCell, str, StudyBudget, str]) -> tuple[StudyCell, dict]:
    from lander_guidance.learning.checkpoint import remove_checkpoint

    cell, data_path, budget, out_path = args
    beside = Path(out_path).with_suffix('')  # <out>/cells/<cell>: its checkpoints in <cell>.checkpoint
    record = train_cell(cell=cell, data_path=data_path, budget=budget, checkpoint_beside=beside)
    write_json(out_path, record)
    remove_checkpoint(beside)  # after the record: a kill in between leaves a finished checkpoint, resumed at once
    return cell, record


def load_cells(out_dir: str | Path, *, budget: StudyBudget | None = None) -> dict[StudyCell, dict]:
    """The cell records kept in ``<out_dir>/cells``; only those trained under ``budget`` when one is given."""
    records = {}
    for path in sorted((Path(out_dir) / 'cells').glob('*.json')):
        record = json.loads(path.read_text())
        if budget is not None and record.get('budget') != asdict(budget):
            continue
        records[StudyCell(**record['cell'])] = record
    return records


def run_study(*, tables: Iterable[str], data_dir: str | Path, out_dir: str | Path, budget: StudyBudget,
              workers: int = 1, on_cell: Callable[[StudyCell, dict, int, int], None] | None = None
              ) -> dict[StudyCell, dict]:
    """Train every cell of ``tables`` not yet kept under ``budget`` in ``out_dir``, ``workers`` at a time
    (one torch thread each); the records of all the tables' cells. ``on_cell(cell, record, done, total)``
    after each cell."""
    if budget.train_trajectories < 1 or budget.max_epochs < 1:
        raise StudyError('train_trajectories and max_epochs must be >= 1')
    from lander_guidance.learning.train import PRESETS

    if budget.preset not in PRESETS:
        raise StudyError(f'unknown preset {budget.preset!r}; known: {", ".join(PRESETS)}')
    cells = list(dict.fromkeys(cell for table in tables for cell in study_cells(table)))
    for problem in sorted({cell.problem for cell in cells}):
        if not dataset_path(data_dir, problem).is_file():
            raise StudyError(f'no dataset {dataset_path(data_dir, problem)} (lander generate --problem {problem})')
    (Path(out_dir) / 'cells').mkdir(parents=True, exist_ok=True)
    kept = load_cells(out_dir, budget=budget)
    todo = [cell for cell in cells if cell not in kept]
    todo.sort(key=lambda cell: (cell.problem, -cell.units * cell.units * cell.hidden_layers))  # long ones first
    jobs = [(cell, str(dataset_path(data_dir, cell.problem)), budget, str(Path(out_dir) / 'cells' / f'{cell.name}.json'))
            for cell in todo]
    done = len(cells) - len(todo)
    with process_pool(workers=workers) if workers > 1 else nullcontext() as pool:
        for cell, record in (pool.map if pool else map)(_run_cell, jobs):
            kept[cell] = record
            done += 1
            if on_cell:
                on_cell(cell, record, done, len(cells))
    return {cell: kept[cell] for cell in cells}


def _mae_text(value: float | None) -> str:
    if value is None:
        return 'diverged'
    return f'{value:.1f}' if value >= 10 else f'{value:.3g}'


def in_paper_units(*, problem: str, control: str, mae: float | None) -> float | None:
    """A validation MAE in the unit of the paper's tables (newtons for RWSC-MOC u1; the control's own unit
    for the others)."""
    if mae is None or (problem, control) not in PAPER_UNITS:
        return mae
    from lander_sim.problems import get_problem

    parameter, _ = PAPER_UNITS[problem, control]
    return mae * float(get_problem(problem).model.parameters[parameter])


def _label(problem: str, control: str) -> str:
    unit = PAPER_UNITS.get((problem, control), (None, None))[1]
    return f'{problem.upper()} {control}' + (f' [{unit}]' if unit else '')


def nonlinearity_table(records: dict[StudyCell, dict]) -> str:
    """Markdown: one row per control, ours and the paper's MAE per activation pair; best of each row in bold."""
    head = ' | '.join(f'{HIDDEN_LETTERS[h]}-{o[0]}' for h, o in ACTIVATION_PAIRS)
    lines = [f'| control | | {head} |', '|' + '---|' * (2 + len(ACTIVATION_PAIRS))]
    for problem, control in STUDY_CONTROLS:
        ours = [records.get(StudyCell(problem=problem, control=control, hidden_layers=4, units=32, hidden=h, output=o))
                for h, o in ACTIVATION_PAIRS]
        values = [in_paper_units(problem=problem, control=control, mae=record['validation_mae']) if record else None
                  for record in ours]
        present = [record is not None for record in ours]
        lines.append(f'| {_label(problem, control)} | ours | {_cells(values, present=present)} |')
        paper = list(PAPER_NONLINEARITY[problem, control])
        missing = len(ACTIVATION_PAIRS) - len(paper)  # the pairs the paper did not train
        lines.append(f'| | paper | {_cells(paper + [None] * missing, present=[True] * len(paper) + [False] * missing)} |')
    return '\n'.join(lines) + ('\n\nhidden-output: t tanh, R ReLU, s softplus (not in the paper); l linear, b bounded '
                                '(clamped to the control bounds). '
                                'RWSC-MOC u2 is our fraction of c3 (0.0698 rad/s); the paper does not give its unit.\n')


def _cells(values: list[float | None], *, present: list[bool] | None = None) -> str:
    present = present or [True] * len(values)
    finite = [v for v, here in zip(values, present) if here and v is not None]
    best = min(finite) if finite else None
    out = []
    for value, here in zip(values, present):
        if not here:
            out.append('–')
        elif value is not None and value == best:
            out.append(f'**{_mae_text(value)}**')
        else:
            out.append(_mae_text(value))
    return ' | '.join(out)


def depth_table(records: dict[StudyCell, dict]) -> str:
    """Markdown: one row per architecture, parameter counts and the MAE of the four controls, ours and the paper's."""
    columns = ' | '.join(_label(p, c) for p, c in DEPTH_COLUMNS)
    lines = [f'| layers × units | parameters, 5 inputs (paper) | | {columns} |', '|' + '---|' * (3 + len(DEPTH_COLUMNS))]
    for layers, units in ARCHITECTURES:
        paper = PAPER_DEPTH[layers, units]
        count = parameter_count(n_inputs=5, hidden_layers=layers - 1, units=units)
        ours = [records.get(StudyCell(problem=p, control=c, hidden_layers=layers - 1, units=units, hidden='relu',
                                      output=DEPTH_OUTPUT[p, c])) for p, c in DEPTH_COLUMNS]
        row = ' | '.join('–' if r is None else _mae_text(in_paper_units(problem=p, control=c, mae=r['validation_mae']))
                         for (p, c), r in zip(DEPTH_COLUMNS, ours))
        lines.append(f'| {layers} × {units} | {count:,} ({paper[0]:,}) | ours | {row} |')
        lines.append('| | | paper | ' + ' | '.join(_mae_text(v) for v in paper[1:]) + ' |')
    return '\n'.join(lines) + ('\n\nL × U: L − 1 hidden layers of U units and the output layer (the paper\'s counting); '
                                'RWSC has 6 inputs, U more parameters. Outputs: bounded for QUAD-QC u2 and '
                                'RWSC-MOC u1, tanh for SSC-MOC u2 and RWSC-MOC u2; ReLU hidden units.\n')


def budget_text(records: dict[StudyCell, dict]) -> str:
    """One line that states the budget the cells were trained under (and the spread of epochs and time)."""
    if not records:
        return 'no cells trained yet\n'
    budgets = {json.dumps(r['budget'], sort_keys=True) for r in records.values()}
    first = next(iter(records.values()))
    epochs = [r['epochs'] for r in records.values()]
    times = [r['train_time_s'] for r in records.values()]
    budget = first['budget']
    pairs = sorted({r['n_fit_pairs'] for r in records.values()})
    validation = sorted({r['n_validation_pairs'] for r in records.values()})
    mixed = ' (cells of several budgets)' if len(budgets) > 1 else ''
    return (f"Budget{mixed}: {budget['train_trajectories']:,} random training trajectories per problem "
            f"({pairs[0]:,}–{pairs[-1]:,} pairs fitted), preset {budget['preset']}, at most {budget['max_epochs']} "
            f"epochs (early stopping on the held-out 5 %), seed {budget['seed']}, one CPU thread per network; "
            f"{min(epochs)}–{max(epochs)} epochs and {min(times):.0f}–{max(times):.0f} s per network. MAE on the "
            f"whole validation split ({validation[0]:,}–{validation[-1]:,} pairs), in the units shown.\n")
