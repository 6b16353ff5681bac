"""Networks (torch), the numpy policy format, and a tiny training run on synthetic data."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lander_guidance.data.store import Split, append_group, write_dataset
from lander_guidance.learning.policy import Policy, PolicyLoadError, default_model_dir, load_policy, save_policy
from lander_sim.problems import get_problem

from lander_guidance.learning.network import ControlNetwork, normalisation
from lander_guidance.learning.train import train_policy

PROBLEM = get_problem('quad-qc')
MODEL = PROBLEM.model
REPO = Path(__file__).resolve().parents[1]


def synthetic_control(states: np.ndarray) -> np.ndarray:
    """A smooth known u(x) of the 5 quad states, saturating at the control bounds."""
    x, z, vx, vz, theta = states.T
    u1 = 0.5 + 0.6 * np.tanh(0.4 * z - 0.3 * vz + 0.2 * x)
    u2 = 1.5 * np.sin(0.5 * x + 0.4 * vx) - theta
    return MODEL.clip_control(np.stack([u1, u2], axis=1))


def synthetic_dataset(path: Path, *, n_trajectories: int, per_trajectory: int, validation: bool = True,
                      seed: int = 0, problem: str = 'quad-qc') -> Path:
    rng = np.random.default_rng(seed)
    lower, upper = np.array(MODEL.initial_area_lower), np.array(MODEL.initial_area_upper)

    def split(n_traj: int, first: int) -> Split:
        n = n_traj * per_trajectory
        state = rng.uniform(lower, upper, size=(n, MODEL.n_state))
        return Split(state=state, control=synthetic_control(state), time=np.zeros(n),
                     trajectory=np.repeat(np.arange(first, first + n_traj), per_trajectory))

    splits = {'train': split(n_trajectories, 0)}
    if validation:
        splits['validation'] = split(max(2, n_trajectories // 10), n_trajectories)
    attrs = {'problem': problem, 'model': MODEL.name, 'state_columns': list(MODEL.state_names),
             'control_columns': list(MODEL.control_names), 'seed': seed, 'code_version': 'test'}
    return write_dataset(path, attrs=attrs, splits=splits)


def random_spec(rng, name: str, bounds, *, hidden: str, output: str, layers: int = 3, units: int = 16) -> dict:
    states = rng.normal(size=(200, MODEL.n_state)) * [3, 5, 2, 2, 0.5]
    net = ControlNetwork(name=name, n_inputs=MODEL.n_state, layers=layers, units=units, hidden=hidden,
                         output=output, **normalisation(states=states, control=rng.uniform(*bounds, size=200),
                                                        output=output, bounds=bounds))
    with torch.no_grad():
        for lin in net.linears:
            lin.bias.normal_(0.0, 0.3)
    return net.to_spec()


def quad_policy(rng, *, hidden='relu', outputs=('bounded', 'bounded'), **kw) -> Policy:
    specs = [random_spec(rng, name, (lo, hi), hidden=hidden, output=out, **kw)
             for name, lo, hi, out in zip(MODEL.control_names, MODEL.control_lower, MODEL.control_upper, outputs)]
    return Policy(problem='quad-qc', state_columns=MODEL.state_names, networks=specs, metadata={})


@pytest.mark.parametrize('hidden', ['relu', 'tanh', 'softplus'])
@pytest.mark.parametrize('output', ['linear', 'bounded', 'tanh'])
def test_numpy_policy_matches_torch(hidden, output):
    rng = np.random.default_rng(1)
    policy = quad_policy(rng, hidden=hidden, outputs=(output, output))
    states = rng.normal(size=(256, MODEL.n_state)) * [3, 5, 2, 2, 0.5]
    expected = []
    for spec in policy.networks:
        net = ControlNetwork.from_spec(spec).double()
        with torch.no_grad():
            expected.append(net(torch.as_tensor(states)).clamp(*spec['bounds']).numpy())
    expected = np.stack(expected, axis=1)
    np.testing.assert_allclose(policy(states), expected, atol=1e-6, rtol=0)
    for row in range(5):  # the single-state path
        np.testing.assert_allclose(policy(states[row]), expected[row], atol=1e-6, rtol=0)
    assert np.all(policy(states) >= policy.lower) and np.all(policy(states) <= policy.upper)


def test_mixed_networks_match_separate_evaluation():
    rng = np.random.default_rng(2)
    specs = [random_spec(rng, 'u1', (0.05, 1.0), hidden='relu', output='tanh', layers=2, units=8),
             random_spec(rng, 'u2', (-1.0, 1.0), hidden='tanh', output='bounded', layers=4, units=12)]
    policy = Policy(problem='quad-qc', state_columns=MODEL.state_names, networks=specs)
    states = rng.normal(size=(64, MODEL.n_state))
    for i, spec in enumerate(specs):
        alone = Policy(problem='quad-qc', state_columns=MODEL.state_names, networks=[spec])
        np.testing.assert_allclose(policy(states)[:, i], alone(states)[:, 0], atol=1e-12)
        np.testing.assert_allclose(policy(states[3])[i], alone(states[3])[0], atol=1e-12)


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    policy = quad_policy(rng, outputs=('tanh', 'bounded'))
    path = save_policy(tmp_path / 'model', problem='quad-qc', state_columns=MODEL.state_names,
                       networks=policy.networks, metadata={'note': 'round trip', 'validation_mae': {'u1': 0.1}})
    assert sorted(p.name for p in path.iterdir()) == ['model.json', 'weights.npz']
    loaded = load_policy(path)
    assert loaded.problem == 'quad-qc' and loaded.control_names == ('u1', 'u2')
    assert loaded.state_columns == MODEL.state_names and loaded.metadata['note'] == 'round trip'
    states = rng.normal(size=(32, MODEL.n_state))
    np.testing.assert_array_equal(loaded(states), policy(states))
    doc = json.loads((path / 'model.json').read_text())
    assert doc['format'] == 'lander_guidance.policy' and doc['networks'][0]['layer_sizes'] == [5, 16, 16, 16, 1]
    # saving again replaces the directory atomically, leaving no temporaries behind
    save_policy(path, problem='quad-qc', state_columns=MODEL.state_names, networks=policy.networks[:1], metadata={})
    assert load_policy(path).control_names == ('u1',)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['model']


def test_corrupt_or_missing_models_are_refused(tmp_path):
    rng = np.random.default_rng(4)
    policy = quad_policy(rng)
    good = save_policy(tmp_path / 'good', problem='quad-qc', state_columns=MODEL.state_names,
                       networks=policy.networks, metadata={})

    def variant(name: str) -> Path:
        target = tmp_path / name
        target.mkdir()
        for f in good.iterdir():
            (target / f.name).write_bytes(f.read_bytes())
        return target

    with pytest.raises(PolicyLoadError, match='no such model directory'):
        load_policy(tmp_path / 'absent')
    (variant('nojson') / 'model.json').unlink()
    (variant('nonpz') / 'weights.npz').unlink()
    (variant('badjson') / 'model.json').write_text('{"format": ')
    (variant('badnpz') / 'weights.npz').write_bytes(b'PK\x03\x04 not really a zip')
    for name, message in (('nojson', 'no model.json'), ('nonpz', 'no weights.npz'), ('badjson', 'not valid JSON'),
                          ('badnpz', 'unreadable')):
        with pytest.raises(PolicyLoadError, match=message):
            load_policy(tmp_path / name)

    arrays = dict(np.load(good / 'weights.npz'))
    shape = variant('shape')
    np.savez(shape / 'weights.npz', **{**arrays, 'u2/W1': np.zeros((16, 15))})
    with pytest.raises(PolicyLoadError, match='layer 1'):
        load_policy(shape)
    nan = variant('nan')
    np.savez(nan / 'weights.npz', **{**arrays, 'u1/b0': np.full(16, np.nan)})
    with pytest.raises(PolicyLoadError, match='non-finite'):
        load_policy(nan)
    missing = variant('missing')
    np.savez(missing / 'weights.npz', **{k: v for k, v in arrays.items() if k != 'u1/W2'})
    with pytest.raises(PolicyLoadError, match='missing'):
        load_policy(missing)
    foreign = variant('foreign')
    (foreign / 'model.json').write_text(json.dumps({'format': 'something else'}))
    with pytest.raises(PolicyLoadError, match='not a lander_guidance.policy'):
        load_policy(foreign)
    with pytest.raises(ValueError, match='shape'):
        policy(np.zeros(4))


def test_default_model_dir_points_into_the_source_tree():
    path = default_model_dir('quad-qc')
    assert path.name == 'quad_qc' and path.parent.name == 'models'


@pytest.mark.parametrize('name', ['quad-qc', 'quad-toc', 'ssc-qc', 'ssc-moc', 'rwsc-qc', 'rwsc-moc', 'tvr-qc',
                                  'tvr-moc'])
def test_every_problem_ships_a_model_with_its_metadata_and_evaluation(name):
    """models/<problem>/: the networks of every control, trained on that problem's data, with the data's checksum,
    the validation MAE and the landing evaluation; its controls stay inside the control box."""
    problem = get_problem(name)
    policy = load_policy(default_model_dir(name))
    meta = json.loads((default_model_dir(name) / 'model.json').read_text())
    assert policy.problem == name and tuple(meta['state_columns']) == problem.model.state_names
    assert meta['metadata']['data']['problem'] == name and meta['metadata']['data']['sha256']['train']
    assert set(meta['metadata']['validation_mae']) == set(problem.model.control_names)
    evaluation = json.loads((default_model_dir(name) / 'evaluation.json').read_text())
    assert evaluation['A']['problem'] == name and 0.0 <= evaluation['A']['success_rate'] <= 1.0
    u = policy(problem.default_initial_state)
    assert np.all(u >= np.asarray(problem.model.control_lower) - 1e-12)
    assert np.all(u <= np.asarray(problem.model.control_upper) + 1e-12)


def test_policy_module_does_not_import_torch():
    code = ('import sys, numpy as np; from lander_guidance.learning import policy; '
            'assert "torch" not in sys.modules, "torch imported"; print("ok")')
    result = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True, timeout=60,
                            env={'PYTHONPATH': str(REPO), 'PATH': '/usr/bin:/bin'})
    assert result.returncode == 0 and 'ok' in result.stdout, result.stderr


def test_tiny_training_run_learns_a_known_function(tmp_path):
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=100, per_trajectory=40)
    result = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'model', layers=2, units=32,
                          seed=0, max_epochs=25, progress=False, threads=1)
    policy = load_policy(result.out_dir)
    assert policy.control_names == ('u1', 'u2')
    meta = policy.metadata
    assert meta['data']['validation_source'] == 'validation' and meta['training']['preset'] == 'default'
    assert set(meta['data']['sha256']) == {'train', 'validation'}
    history = meta['history']['u2']['validation_mae']
    # predicting the mean would give an MAE of about 0.6 (u1) and 0.7 (u2); a fitted network is far better
    assert result.validation_mae['u1'] < 0.06 and result.validation_mae['u2'] < 0.12, result.validation_mae
    assert history[-1] < 0.5 * history[0]
    # the numpy policy reproduces the training-side MAE
    rng = np.random.default_rng(9)
    states = rng.uniform(MODEL.initial_area_lower, MODEL.initial_area_upper, size=(2000, MODEL.n_state))
    mae = np.mean(np.abs(policy(states) - synthetic_control(states)), axis=0)
    assert mae[0] < 0.08 and mae[1] < 0.15


def test_interrupt_keeps_the_best_model_so_far(tmp_path, monkeypatch):
    import lander_guidance.learning.train as training

    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=20, per_trajectory=20)
    calls, real_mse = [], training._mse

    def mse_then_interrupt(*args):
        calls.append(1)
        if len(calls) == 3:  # during the third epoch of u1
            raise KeyboardInterrupt
        return real_mse(*args)

    monkeypatch.setattr(training, '_mse', mse_then_interrupt)
    result = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'model', layers=1, units=8,
                          max_epochs=10, progress=False, threads=1)
    assert result.interrupted and result.epochs == {'u1': 2, 'u2': 0}
    meta = load_policy(tmp_path / 'model').metadata
    assert meta['interrupted'] and meta['trained'] == {'u1': True, 'u2': False}


def test_training_refuses_a_dataset_of_another_problem(tmp_path):
    data = synthetic_dataset(tmp_path / 'other.h5', n_trajectories=4, per_trajectory=5, problem='ssc-moc')
    with pytest.raises(ValueError, match='ssc-moc'):
        train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'm', progress=False)


def test_cli_train(tmp_path):
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=20, per_trajectory=20, validation=False)
    cli = [sys.executable, '-c', 'import sys; from lander_guidance.commands import train; import argparse; '
           'p = argparse.ArgumentParser(); s = p.add_subparsers(); train.register(s); '
           'a = p.parse_args(sys.argv[1:]); sys.exit(a.handler(a))', 'train']
    env = {'PYTHONPATH': str(REPO), 'PATH': '/usr/bin:/bin'}
    ok = subprocess.run([*cli, '--problem', 'quad-qc', '--data', str(data), '--out', str(tmp_path / 'm'),
                         '--layers', '2', '--units', '8', '--max-epochs', '2', '--no-progress', '--threads', '1'],
                        capture_output=True, text=True, timeout=120, env=env)
    assert ok.returncode == 0, ok.stderr
    assert 'u1: validation MAE' in ok.stdout and 'u2: validation MAE' in ok.stdout
    assert load_policy(tmp_path / 'm').metadata['data']['validation_source'] == 'holdout'
    bad = subprocess.run([*cli, '--problem', 'quad-qc', '--data', str(tmp_path / 'absent.h5'),
                          '--out', str(tmp_path / 'x')], capture_output=True, text=True, timeout=120, env=env)
    assert bad.returncode != 0 and 'absent.h5' in bad.stderr and 'Traceback' not in bad.stderr


def test_paper_preset_is_sgd_with_momentum_and_patience(tmp_path):
    """The paper's training: SGD, learning rate 1e-3, momentum 0.9, batch 8, patience 5 on a held-out 5 %."""
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=40, per_trajectory=10)
    result = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'model', preset='paper', layers=2,
                          units=8, seed=1, max_epochs=400, progress=False, threads=1)
    meta = load_policy(result.out_dir).metadata
    optimizer = meta['training']['optimizer']
    assert meta['training']['preset'] == 'paper'
    assert (optimizer['optimizer'], optimizer['lr'], optimizer['momentum'], optimizer['batch'],
            optimizer['patience']) == ('sgd', 1e-3, 0.9, 8, 5)
    for control in ('u1', 'u2'):
        epochs, best = meta['epochs'][control], meta['best_epoch'][control]
        # early stopping: training ends exactly `patience` epochs after the last improvement (or at the cap)
        assert epochs == best + 5 < 400


def test_near_target_weight_fits_the_pairs_near_the_target_better(tmp_path):
    """Pairs within the radius (tolerance units) weigh W in the loss: with W = 50 the network fits them
    better than unweighted training of the same budget, seed and data."""
    rng = np.random.default_rng(4)
    far = rng.uniform(MODEL.initial_area_lower, MODEL.initial_area_upper, size=(3800, MODEL.n_state))
    near = rng.normal(0.0, [0.05, 0.05, 0.05, 0.05, 0.005], size=(200, MODEL.n_state))
    near[:, 1] += 0.1  # just above the target, within a few tolerance units
    states = np.concatenate([far, near])
    assert np.all(PROBLEM.tolerance_units_distance(near) < 5.0)
    # near the target u2 steps away from the smooth function around it (which is about 0 there)
    control = synthetic_control(states)
    control[len(far):, 1] = 0.9
    order = rng.permutation(len(states))
    split = Split(state=states[order], control=control[order], time=np.zeros(len(states)),
                  trajectory=np.arange(len(states)) // 10)
    attrs = {'problem': 'quad-qc', 'model': MODEL.name, 'state_columns': list(MODEL.state_names),
             'control_columns': list(MODEL.control_names), 'seed': 0, 'code_version': 'test'}
    data = write_dataset(tmp_path / 'data.h5', attrs=attrs, splits={'train': split})
    errors = {}
    for weight in (1.0, 50.0):
        out = tmp_path / f'model_{weight:g}'
        result = train_policy(problem='quad-qc', data_path=data, out_dir=out, layers=2, units=32, seed=0,
                              max_epochs=40, progress=False, threads=1, near_target_weight=weight)
        meta = load_policy(result.out_dir).metadata
        assert meta['training']['hyperparameters']['near_target_weight'] == weight
        errors[weight] = np.mean(np.abs(load_policy(out)(near)[:, 1] - control[len(far):, 1]))
    assert errors[50.0] < 0.7 * errors[1.0], errors
    with pytest.raises(ValueError, match='near_target_weight'):
        train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'bad', near_target_weight=-1.0,
                     progress=False)


def test_extra_data_adds_its_train_split_and_keeps_the_validation_of_the_main_file(tmp_path):
    main_data = synthetic_dataset(tmp_path / 'main.h5', n_trajectories=30, per_trajectory=10, seed=1)
    wide = synthetic_dataset(tmp_path / 'wide.h5', n_trajectories=20, per_trajectory=10, seed=2, validation=False)
    result = train_policy(problem='quad-qc', data_path=main_data, out_dir=tmp_path / 'model', layers=1, units=8,
                          max_epochs=1, progress=False, threads=1, extra_data=(wide,))
    record = load_policy(result.out_dir).metadata['data']
    assert record['n_train_trajectories'] == 50  # 30 + 20, the trajectory numbers of the second offset
    assert record['n_fit_pairs'] + record['n_holdout_pairs'] == 500
    assert record['n_validation_pairs'] == 30 // 10 * 10 and record['validation_source'] == 'validation'
    assert list(record['extra_train_data']) == [str(wide)]
    other = synthetic_dataset(tmp_path / 'other.h5', n_trajectories=4, per_trajectory=5, problem='ssc-moc')
    with pytest.raises(ValueError, match='ssc-moc'):
        train_policy(problem='quad-qc', data_path=main_data, out_dir=tmp_path / 'm2', extra_data=(other,),
                     progress=False)


def test_training_on_from_a_model_keeps_its_network_and_fits_the_aggregated_groups(tmp_path):
    """``init_model``: the first epoch starts from the given weights and normalisation; the pairs of the dataset's
    aggregated groups are fitted, weighted, beside its train split."""
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=100, per_trajectory=40)
    first = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'first', layers=2, units=32,
                         hidden='softplus', seed=0, max_epochs=25, progress=False, threads=1)
    rng = np.random.default_rng(5)
    corner = rng.uniform([-1.0, 15.0, -0.2, 0.5, 0.2], [1.0, 20.0, 0.2, 1.0, 0.3], size=(400, MODEL.n_state))
    control = synthetic_control(corner)  # u2 within its bounds there (the bounded output passes gradients)
    control[:, 1] = np.clip(control[:, 1] - 0.6, -1.0, 1.0)  # the aggregated labels disagree in that corner
    table = {'initial_state': corner[::20], 'costate0': np.zeros((20, 5)), 'final_time': np.ones(20),
             'cost': np.ones(20), 'walk': np.arange(20), 'step': np.zeros(20, dtype=np.int64)}
    append_group(data, name='round_001', attrs={'round': 1},
                 split=Split(state=corner, control=control, time=np.zeros(400),
                             trajectory=np.repeat(np.arange(20), 20), trajectories=table))
    on = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'on', preset='finetune',
                      init_model=first.out_dir, seed=0, max_epochs=6, progress=False, threads=1,
                      aggregated_weight=10.0)
    before, after = load_policy(first.out_dir), load_policy(on.out_dir)
    meta = after.metadata
    assert meta['training']['preset'] == 'finetune' and meta['data']['n_aggregated_pairs'] == 400
    assert list(meta['data']['aggregated_groups']) == ['aggregated/round_001']
    for a, b in zip(before.networks, after.networks):  # the architecture and normalisation are the given model's
        assert (a['layer_sizes'], a['hidden'], a['output']) == (b['layer_sizes'], 'softplus', b['output'])
        np.testing.assert_array_equal(a['input_mean'], b['input_mean'])
        assert a['output_std'] == b['output_std']
    # from the given weights: after one epoch the MAE is near the first model's, not a fresh network's
    fresh = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'fresh', layers=2, units=32,
                         hidden='softplus', seed=0, max_epochs=1, progress=False, threads=1)
    assert on.history['u2']['validation_mae'][0] < 0.5 * fresh.validation_mae['u2']
    error = lambda policy: np.mean(np.abs(policy(corner)[:, 1] - control[:, 1]))  # noqa: E731
    assert error(after) < 0.5 * error(before), (error(before), error(after))
    with pytest.raises(ValueError, match='ssc-moc'):
        other = tmp_path / 'other'
        save_policy(other, problem='ssc-moc', state_columns=MODEL.state_names, networks=before.networks,
                    metadata={})
        train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'x', init_model=other, progress=False)
