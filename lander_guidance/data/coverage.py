"""How well a dataset's random walks cover the initialization area A (the paper's random-walk figure).

One histogram per state variable of the trajectories' initial states, with the bounds of A; for the
``tvr`` problems the joint distribution of x and vx; and about a hundred walks drawn as paths of their
initial states in the (x, z) plane. The coverage of variable i is the share of ``COVERAGE_BINS``
equal bins over [lower_i, upper_i] of A that hold at least one initial state.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lander_guidance.data.store import DatasetError, Split, read_attrs, read_split

COVERAGE_BINS = 20
PATH_WALKS = 100
HISTOGRAM_BINS = 40


def coverage_fractions(initial_states: np.ndarray, lower, upper, *, bins: int = COVERAGE_BINS) -> np.ndarray:
    """Per column of ``initial_states`` (T, n): the share of ``bins`` equal bins over [lower, upper] that
    hold at least one value (the upper bound falls in the last bin; values outside do not count)."""
    states = np.asarray(initial_states, dtype=float).reshape(-1, len(lower))
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    fractions = np.zeros(len(lower))
    for i, (lo, hi) in enumerate(zip(lower, upper)):
        values = states[:, i]
        if not hi > lo:  # a fixed variable: covered when some state has its value
            fractions[i] = float(np.any(values == lo))
            continue
        counts, _ = np.histogram(values, bins=bins, range=(lo, hi))
        fractions[i] = np.count_nonzero(counts) / bins
    return fractions


@dataclass(frozen=True, kw_only=True)
class _Loaded:
    path: Path
    split_name: str
    problem: str
    names: list[str]
    units: list[str]
    lower: np.ndarray
    upper: np.ndarray
    split: Split


def _load(dataset_path: str | Path, split: str) -> _Loaded:
    path = Path(dataset_path)
    attrs = read_attrs(path)
    data = read_split(path, split)
    try:
        names = list(attrs['state_columns'])
        units = list(attrs['state_units'])
        lower = np.asarray(attrs['initial_area']['lower'], dtype=float)
        upper = np.asarray(attrs['initial_area']['upper'], dtype=float)
    except (KeyError, TypeError) as error:
        raise DatasetError(f'{path}: attributes state_columns, state_units and initial_area are needed '
                           f'for a coverage figure ({error})') from error
    for name in ('initial_state', 'walk', 'step'):
        if name not in data.trajectories:
            raise DatasetError(f'{path}: split {split!r} has no trajectories/{name} table')
    if not (len(names) == len(units) == len(lower) == len(upper) == data.trajectories['initial_state'].shape[1]):
        raise DatasetError(f'{path}: state columns, units, initial_area and initial_state widths disagree')
    return _Loaded(path=path, split_name=split, problem=str(attrs.get('problem', '?')), names=names, units=units,
                   lower=lower, upper=upper, split=data)


def _statistics(loaded: _Loaded, bins: int) -> dict[str, float]:
    fractions = coverage_fractions(loaded.split.trajectories['initial_state'], loaded.lower, loaded.upper, bins=bins)
    return {name: float(value) for name, value in zip(loaded.names, fractions)}


def coverage_statistics(*, dataset_path: str | Path, split: str = 'train',
                        bins: int = COVERAGE_BINS) -> dict[str, float]:
    """State name -> share of the ``bins`` equal bins over A's range that hold an initial state of ``split``."""
    return _statistics(_load(dataset_path, split), bins)


def _label(name: str, unit: str) -> str:
    return f'{name} [{unit}]' if unit else name


def _bin_edges(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``HISTOGRAM_BINS`` equal bins over [lo, hi], extended by whole bins to a margin and to every value."""
    if not hi > lo:
        return np.linspace(lo - 1.0, lo + 1.0, HISTOGRAM_BINS + 1)
    width = (hi - lo) / HISTOGRAM_BINS
    first = min(-2, math.floor((values.min() - lo) / width))
    last = max(HISTOGRAM_BINS + 2, math.ceil((values.max() - lo) / width))
    return lo + width * np.arange(first, last + 1)


def _walk_paths(table: dict[str, np.ndarray], count: int) -> list[np.ndarray]:
    """Row indices of up to ``count`` walks (a fixed, seeded choice), each in step order."""
    walks = np.unique(table['walk'])
    if walks.size > count:
        walks = np.sort(np.random.default_rng(0).choice(walks, size=count, replace=False))
    paths = []
    for walk in walks:
        rows = np.flatnonzero(table['walk'] == walk)
        paths.append(rows[np.argsort(table['step'][rows], kind='stable')])
    return paths


def _draw(loaded: _Loaded, out_png: str | Path, fractions: dict[str, float]) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    table = loaded.split.trajectories
    states = np.asarray(table['initial_state'], dtype=float)
    names = loaded.names
    joint = loaded.problem.startswith('tvr') and 'x' in names and 'vx' in names
    plane = 'x' in names and 'z' in names
    panels = len(names) + int(joint) + int(plane)
    columns = min(3, panels)
    rows = math.ceil(panels / columns)
    fig = Figure(figsize=(4.6 * columns, 3.6 * rows), layout='constrained')
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, columns, k + 1) for k in range(panels)]
    for i, (ax, name, unit) in enumerate(zip(axes, names, loaded.units)):
        lo, hi = loaded.lower[i], loaded.upper[i]
        ax.hist(states[:, i], bins=_bin_edges(states[:, i], lo, hi), color='tab:blue', alpha=0.8)
        for bound in (lo, hi):
            ax.axvline(bound, color='tab:red', linestyle='--', linewidth=1.2)
        ax.set_xlabel(_label(name, unit))
        ax.set_ylabel('trajectories')
        ax.set_title(f'{name}: {fractions[name]:.0%} of A covered', fontsize=10)
    k = len(names)
    if joint:
        ix, iv = names.index('x'), names.index('vx')
        ax = axes[k]
        k += 1
        image = ax.hist2d(states[:, ix], states[:, iv], bins=HISTOGRAM_BINS,
                          range=[(loaded.lower[ix], loaded.upper[ix]), (loaded.lower[iv], loaded.upper[iv])],
                          cmap='viridis', cmin=1)[3]
        fig.colorbar(image, ax=ax, label='trajectories')
        ax.set_xlabel(_label('x', loaded.units[ix]))
        ax.set_ylabel(_label('vx', loaded.units[iv]))
        ax.set_title('joint distribution of x and vx', fontsize=10)
    if plane:
        ix, iz = names.index('x'), names.index('z')
        ax = axes[k]
        paths = _walk_paths(table, PATH_WALKS)
        for rows_of_walk in paths:
            ax.plot(states[rows_of_walk, ix], states[rows_of_walk, iz], linewidth=0.7, alpha=0.8)
            ax.plot(states[rows_of_walk[0], ix], states[rows_of_walk[0], iz], 'k.', markersize=3)
        ax.add_patch(Rectangle((loaded.lower[ix], loaded.lower[iz]), loaded.upper[ix] - loaded.lower[ix],
                               loaded.upper[iz] - loaded.lower[iz], fill=False, edgecolor='tab:red',
                               linestyle='--', linewidth=1.2))
        ax.set_xlabel(_label('x', loaded.units[ix]))
        ax.set_ylabel(_label('z', loaded.units[iz]))
        ax.set_title(f'{len(paths)} random walks (initial states, dots: starts)', fontsize=10)
    n_walks = int(np.unique(table['walk']).size)
    fig.suptitle(f'{loaded.problem}: initial states of the {loaded.split.n_trajectories} {loaded.split_name} '
                 f'trajectories ({n_walks} random walks); dashed: bounds of A')
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f'.{out.name}.tmp')
    try:
        fig.savefig(tmp, format='png', dpi=120)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def coverage_report(*, dataset_path: str | Path, out_png: str | Path, split: str = 'train',
                    bins: int = COVERAGE_BINS) -> tuple[Path, dict[str, float]]:
    """The figure of ``plot_coverage`` and the numbers of ``coverage_statistics``, reading the file once."""
    loaded = _load(dataset_path, split)
    fractions = _statistics(loaded, bins)
    return _draw(loaded, out_png, fractions), fractions


def plot_coverage(*, dataset_path: str | Path, out_png: str | Path, split: str = 'train') -> Path:
    """Draw the coverage figure of ``split`` of the dataset at ``dataset_path`` to ``out_png`` (PNG,
    written atomically); returns its path. ``DatasetError`` for an unusable file."""
    return coverage_report(dataset_path=dataset_path, out_png=out_png, split=split)[0]
