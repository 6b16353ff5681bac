"""`lander export`: the ONNX graph (onnxruntime) and the C99 source (gcc) compute the numpy policy, for every
shipped model and for a policy with every activation and output type; bad requests are refused clearly."""
import ctypes
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lander_guidance.cli import main as lander
from lander_guidance.learning.export import (C_HEADER, C_SOURCE, ONNX_INPUT, ONNX_OUTPUT, c_sources, onnx_model,
                                             write_c, write_onnx)
from lander_guidance.learning.policy import Policy, default_model_dir, load_policy, save_policy
from lander_sim.problems import PROBLEMS

N_STATES = 10_000
# Agreement with the numpy policy, relative, with the control's range as the floor for controls near zero: the
# numpy policy folds the normalisation into the weights and sums in BLAS's order, so the two differ by rounding
# alone. Measured on the shipped models: at most 1.9e-14 (C) and 1.7e-14 (ONNX) on this floored scale.
C_RTOL = 1e-12
ONNX_RTOL = 1e-9
CFLAGS = ['-std=c99', '-pedantic', '-Wall', '-Wextra', '-Werror', '-O2']
LIBM = {'tanh', 'exp', 'log1p'}  # the only library functions the generated C may call (softplus: exp, log1p)


def _states(policy: Policy) -> np.ndarray:
    """States over mean ± 4 standard deviations of the training states: clipped and unclipped controls."""
    lower, upper = policy.input_box(sigmas=4.0)
    return np.random.default_rng(0).uniform(lower, upper, size=(N_STATES, policy.n_state))


def _assert_agrees(got: np.ndarray, policy: Policy, states: np.ndarray, *, rtol: float) -> None:
    expected = policy(states)
    assert got.shape == expected.shape and got.dtype == np.float64
    inside = (expected > policy.lower) & (expected < policy.upper)
    assert np.all(inside.sum(axis=0) >= 100)  # the unclipped networks are compared, not only the bounds
    span = policy.upper - policy.lower
    assert np.all(np.abs(got - expected) <= rtol * np.maximum(np.abs(expected), span))


def _every_kind_of_network(tmp_path: Path) -> Policy:
    """Four controls of different depths: relu/bounded, tanh/tanh, tanh/linear, softplus/bounded (random weights)."""
    rng = np.random.default_rng(1)
    n_state = 4

    def network(name, sizes, hidden, output, bounds):
        return {'name': name, 'hidden': hidden, 'output': output, 'bounds': bounds,
                'weights': [rng.normal(0, 1 / np.sqrt(a), (a, b)) for a, b in zip(sizes[:-1], sizes[1:])],
                'biases': [rng.normal(0, 0.1, b) for b in sizes[1:]],
                'input_mean': rng.normal(0, 3, n_state), 'input_std': rng.uniform(0.5, 4, n_state),
                'output_mean': 0.2, 'output_std': 0.7, 'output_scale': 1.3}

    networks = [network('thrust', [n_state, 16, 16, 1], 'relu', 'bounded', [0.0, 1.0]),
                network('rate', [n_state, 8, 1], 'tanh', 'tanh', [-0.5, 0.9]),
                network('gimbal', [n_state, 12, 12, 12, 1], 'tanh', 'linear', [-1.0, 1.5]),
                network('lift', [n_state, 10, 10, 1], 'softplus', 'bounded', [-2.0, 2.0])]
    path = save_policy(tmp_path / 'synthetic', problem='synthetic', state_columns=['a', 'b', 'c', 'd'],
                       networks=networks, metadata={})
    return load_policy(path)


def _policies(tmp_path: Path) -> dict[str, Policy]:
    return {'synthetic': _every_kind_of_network(tmp_path), **{
        name: load_policy(default_model_dir(name)) for name in PROBLEMS}}


@pytest.fixture(scope='module')
def policies(tmp_path_factory):
    return _policies(tmp_path_factory.mktemp('models'))


@pytest.mark.parametrize('name', ['synthetic', *PROBLEMS])
def test_onnx_graph_computes_the_numpy_policy(policies, tmp_path, name):
    import onnx
    import onnxruntime

    policy = policies[name]
    path = write_onnx(policy, path=tmp_path / 'policy.onnx')
    model = onnx.load(str(path))
    assert [o.version for o in model.opset_import if o.domain in ('', 'ai.onnx')][0] >= 17
    session = onnxruntime.InferenceSession(str(path), providers=['CPUExecutionProvider'])
    (given,), (returned,) = session.get_inputs(), session.get_outputs()
    assert (given.name, given.type, given.shape[1]) == (ONNX_INPUT, 'tensor(double)', policy.n_state)
    assert (returned.name, returned.type, returned.shape[1]) == (ONNX_OUTPUT, 'tensor(double)', policy.n_control)
    states = _states(policy)
    _assert_agrees(session.run(None, {ONNX_INPUT: states})[0], policy, states, rtol=ONNX_RTOL)
    one = session.run(None, {ONNX_INPUT: states[:1]})[0]  # a batch of one
    _assert_agrees(np.concatenate([one, session.run(None, {ONNX_INPUT: states[1:]})[0]]), policy, states,
                   rtol=ONNX_RTOL)


def _compile(directory: Path) -> Path:
    """Compile the export into a shared library with gcc (warnings are errors); check what it links."""
    source = directory / C_SOURCE
    objects = directory / 'lander_policy.o'
    subprocess.run(['gcc', *CFLAGS, '-fPIC', '-c', '-o', str(objects), str(source)], check=True)
    undefined = set(subprocess.run(['nm', '-u', str(objects)], capture_output=True, text=True,
                                   check=True).stdout.split()) - {'U'}
    assert undefined <= LIBM, undefined  # no allocation, no I/O: libm alone
    library = directory / 'liblander_policy.so'
    subprocess.run(['gcc', '-shared', '-o', str(library), str(objects), '-lm'], check=True)
    return library


@pytest.mark.parametrize('name', ['synthetic', *PROBLEMS])
def test_c_source_computes_the_numpy_policy(policies, tmp_path, name):
    policy = policies[name]
    assert sorted(p.name for p in write_c(policy, directory=tmp_path)) == sorted([C_HEADER, C_SOURCE])
    function = ctypes.CDLL(str(_compile(tmp_path))).lander_policy
    pointer = ctypes.POINTER(ctypes.c_double)
    function.argtypes, function.restype = [pointer, pointer], None
    states = np.ascontiguousarray(_states(policy))
    got = np.empty((len(states), policy.n_control))
    for state, control in zip(states, got):
        function(state.ctypes.data_as(pointer), control.ctypes.data_as(pointer))
    _assert_agrees(got, policy, states, rtol=C_RTOL)


def test_c_weights_are_constants_that_round_trip_exactly(policies):
    policy = policies['quad-qc']
    text = c_sources(policy)[C_SOURCE]
    assert 'malloc' not in text and 'static const double n1_w2[32][32] = ' in text
    for index, spec in enumerate(policy.networks):
        for layer, weights in enumerate(spec['weights']):
            body = re.search(rf'static const double n{index}_w{layer}\[[^=]*= (.*?);\n', text, re.S).group(1)
            values = np.array([float(v) for v in re.findall(r'[-+0-9.eE]+', body)])
            np.testing.assert_array_equal(values, weights.ravel())  # bit for bit


def test_the_header_declares_the_function_and_the_sizes(policies):
    header = c_sources(policies['tvr-moc'])[C_HEADER]
    assert 'void lander_policy(const double *state, double *control);' in header
    assert '#define LANDER_POLICY_N_STATE 7' in header and '#define LANDER_POLICY_N_CONTROL 2' in header


def test_lander_export_writes_both_formats(tmp_path):
    model = default_model_dir('quad-qc')
    for fmt, out in (('onnx', tmp_path / 'quad_qc.onnx'), ('c', tmp_path / 'c')):
        result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'export', '--model', str(model),
                                 '--format', fmt, '--out', str(out)], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        written = [str(out)] if fmt == 'onnx' else [str(out / C_HEADER), str(out / C_SOURCE)]
        assert result.stdout.split() == written
    policy, source = load_policy(model), model.resolve().name  # the source is named in the files' comments
    assert (tmp_path / 'quad_qc.onnx').read_bytes() == onnx_model(policy, source=source).SerializeToString()
    assert (tmp_path / 'c' / C_SOURCE).read_text() == c_sources(policy, source=source)[C_SOURCE]


def _refused(capsys, *arguments: str) -> str:
    try:
        status = lander(['export', *arguments])
    except SystemExit as exit:  # argparse's own refusals
        status = exit.code
    captured = capsys.readouterr()
    assert status == 2 and captured.out == ''
    return captured.err


def test_a_bad_model_directory_is_refused(capsys, tmp_path):
    (tmp_path / 'empty').mkdir()
    out = str(tmp_path / 'p.onnx')
    assert 'no such model directory' in _refused(capsys, '--model', str(tmp_path / 'none'), '--format', 'onnx',
                                                 '--out', out)
    assert 'no model.json' in _refused(capsys, '--model', str(tmp_path / 'empty'), '--format', 'c', '--out', out)
    assert not Path(out).exists()


def test_an_unknown_format_is_refused(capsys, tmp_path):
    error = _refused(capsys, '--model', str(default_model_dir('quad-qc')), '--format', 'tflite',
                     '--out', str(tmp_path / 'p'))
    assert "invalid choice: 'tflite'" in error and 'onnx' in error


@pytest.mark.parametrize('fmt, out, message', [
    ('onnx', 'a_file/policy.onnx', 'Not a directory'),  # a regular file where the folder should be
    ('onnx', 'a_directory', 'is a directory'),
    ('c', 'a_file', 'not a directory'),
    ('c', 'a_file/c', 'cannot write'),
])
def test_an_unwritable_output_path_is_refused(capsys, tmp_path, fmt, out, message):
    (tmp_path / 'a_file').write_text('')
    (tmp_path / 'a_directory').mkdir()
    error = _refused(capsys, '--model', str(default_model_dir('quad-qc')), '--format', fmt,
                     '--out', str(tmp_path / out))
    assert error.startswith('lander export: cannot write') and message in error, error
