"""Coverage of the initialization area A: the figure is a valid PNG, the fractions are exact."""
import json

import numpy as np
import pytest

from lander_guidance.cli import main
from lander_guidance.data.coverage import coverage_fractions, coverage_statistics, plot_coverage
from lander_guidance.data.store import DatasetError, Split, write_dataset

NAMES = ['x', 'z', 'vx', 'vz', 'theta']
UNITS = ['m', 'm', 'm/s', 'm/s', 'rad']
LOWER = [-5.0, 2.5, -1.0, -1.0, -0.3]
UPPER = [5.0, 20.0, 1.0, 1.0, 0.3]


def _dataset(path, *, problem='quad-qc', walks=6, steps=20, seed=0):
    """A synthetic dataset like a generated one: x covers exactly the lower half of A's range
    (bins 0..9 of 20), z a single bin, the other variables all of A."""
    rng = np.random.default_rng(seed)
    count = walks * steps
    lower, upper = np.array(LOWER), np.array(UPPER)
    initial = rng.uniform(lower, upper, size=(count, 5))
    initial[:, 0] = np.linspace(-5.0, -0.01, count)  # [-5, 0): the first 10 of 20 bins
    initial[:, 1] = 3.0  # one bin of 20
    for i in (2, 3, 4):  # make sure every bin is hit
        initial[:20, i] = lower[i] + (np.arange(20) + 0.5) * (upper[i] - lower[i]) / 20
    pairs = 3
    split = Split(state=np.repeat(initial, pairs, axis=0), control=np.zeros((count * pairs, 2)),
                  time=np.tile(np.arange(pairs) * 0.1, count), trajectory=np.repeat(np.arange(count), pairs),
                  trajectories={'initial_state': initial, 'costate0': np.zeros((count, 5)),
                                'final_time': np.full(count, 3.0), 'cost': np.ones(count),
                                'walk': np.repeat(np.arange(walks), steps), 'step': np.tile(np.arange(steps), walks)})
    attrs = {'problem': problem, 'model': 'quad', 'model_parameters': {}, 'state_columns': NAMES,
             'state_units': UNITS, 'control_columns': ['u1', 'u2'], 'control_units': ['1', '1'],
             'initial_area': {'lower': LOWER, 'upper': UPPER}, 'seed': seed, 'code_version': 'test',
             'generator': {'eta': 0.02}}
    return write_dataset(path, attrs=attrs, splits={'train': split, 'validation': split})


def test_coverage_fractions_of_a_constructed_case():
    lower, upper = [0.0, 0.0, 1.0], [1.0, 2.0, 1.0]
    states = np.array([[0.0, 2.0, 1.0], [0.49, 2.5, 1.0], [0.2, -1.0, 1.0]])  # upper bound in the last bin
    np.testing.assert_allclose(coverage_fractions(states, lower, upper), [3 / 20, 1 / 20, 1.0])  # bins 0, 4, 9
    assert coverage_fractions(states[:, :2], lower[:2], upper[:2], bins=2).tolist() == [0.5, 0.5]


@pytest.mark.parametrize('problem', ['quad-qc', 'tvr-qc'])  # tvr: with the joint (x, vx) panel
def test_plot_coverage_writes_a_png_and_the_fractions_are_right(tmp_path, problem):
    data = _dataset(tmp_path / 'data.h5', problem=problem)
    out = plot_coverage(dataset_path=data, out_png=tmp_path / 'figs' / 'coverage.png')
    assert out == tmp_path / 'figs' / 'coverage.png'
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and out.stat().st_size > 10_000
    assert [p.name for p in out.parent.iterdir()] == ['coverage.png']  # no temporary file left
    fractions = coverage_statistics(dataset_path=data, split='validation')
    assert fractions == {'x': 0.5, 'z': 0.05, 'vx': 1.0, 'vz': 1.0, 'theta': 1.0}


def test_coverage_command(tmp_path, capsys):
    data = _dataset(tmp_path / 'data.h5')
    assert main(['coverage', '--data', str(data), '--out', str(tmp_path / 'c.png'), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['png'] == str(tmp_path / 'c.png') and report['coverage']['x'] == 0.5
    assert main(['coverage', '--data', str(data), '--out', str(tmp_path / 'd.png'), '--split', 'train']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == str(tmp_path / 'd.png') and len(lines) == 6 and '0.50' in lines[1]
    assert main(['coverage', '--data', str(tmp_path / 'missing.h5'), '--out', str(tmp_path / 'e.png')]) == 2
    assert 'lander coverage' in capsys.readouterr().err and not (tmp_path / 'e.png').exists()
    with pytest.raises(DatasetError, match='no split'):
        coverage_statistics(dataset_path=data, split='test')
