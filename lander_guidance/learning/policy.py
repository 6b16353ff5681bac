"""Trained guidance policy in a portable format, evaluated with numpy only (no torch).

A model is a directory (format ``lander_guidance.policy`` version 1)::

    model.json   {"format": "lander_guidance.policy", "format_version": 1,
                  "problem": "quad-qc", "state_columns": ["x", ...], "controls": ["u1", "u2"],
                  "networks": [{"name": "u1", "layer_sizes": [5, 32, ..., 1],
                                "hidden": "relu"|"tanh"|"softplus", "output": "linear"|"bounded"|"tanh",
                                "bounds": [lower, upper],              # control units
                                "input_mean": [...], "input_std": [...], # SI units of the state
                                "output_mean": m, "output_std": s, "output_scale": k}, ...],
                  "metadata": {...}}                                    # free-form (training record)
    weights.npz  "<control>/W<i>" (fan_in, fan_out) and "<control>/b<i>" (fan_out,), float64

One network per control (order of ``controls``). With ``x_n = (x - input_mean) / input_std`` and
``z = W_L·g(…g(W_0·x_n + b_0)…) + b_L`` (``g`` the hidden activation), a network gives
``u = m + s·k·g_out(z)`` with ``g_out`` the identity (``linear``, ``bounded``) or ``tanh``; the policy
then clips ``u`` to ``bounds`` (which *is* the ``bounded`` output, done in control units).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from lander_guidance.share import shared_path

FORMAT = 'lander_guidance.policy'
FORMAT_VERSION = 1
MODEL_FILE = 'model.json'
WEIGHTS_FILE = 'weights.npz'
_LOG_2 = math.log(2.0)
HIDDEN = ('relu', 'tanh', 'softplus')  # softplus(z) = log(1 + e^z) - log 2 (0 at 0)
OUTPUTS = ('linear', 'bounded', 'tanh')
_ACTIVATIONS = {  # in place on float64 arrays
    'relu': lambda h: np.maximum(h, 0.0, out=h),
    'tanh': lambda h: np.tanh(h, out=h),
    'softplus': lambda h: np.subtract(np.logaddexp(0.0, h, out=h), _LOG_2, out=h),
}
_SPEC_KEYS = ('name', 'hidden', 'output', 'bounds', 'input_mean', 'input_std',
              'output_mean', 'output_std', 'output_scale')
# pre-activation of the constant unit that carries the biases through a hidden layer; its value g(k) (1 for
# relu and tanh, 40 - log 2 for softplus) divides the next layer's bias row
_CONSTANT_PREACTIVATION = {'relu': 1.0, 'tanh': 40.0, 'softplus': 40.0}


class PolicyLoadError(ValueError):
    """A model directory that cannot be used: missing, corrupt, inconsistent or non-finite."""


def default_model_dir(problem: str) -> Path:
    """The shipped model of ``problem``: the installed share directory if present, else ``<repo>/models/<slug>``."""
    return shared_path(f"models/{problem.replace('-', '_')}")


class Policy:
    """u(x): the networks of all controls of a problem; ``policy(state)`` returns the clipped control.

    ``state`` (n_state,) -> (n_control,), or (B, n_state) -> (B, n_control); SI units in the order of
    ``state_columns``, controls in the order of ``control_names``. Single-state calls reuse internal
    buffers: one instance must not be called from several threads at once.
    """

    def __init__(self, *, problem: str, state_columns, networks: list[dict], metadata: dict | None = None) -> None:
        self.problem = str(problem)
        self.state_columns = tuple(str(c) for c in state_columns)
        self.networks = [_check_spec(spec, len(self.state_columns)) for spec in networks]
        if not self.networks:
            raise PolicyLoadError('a policy needs at least one network')
        self.control_names = tuple(spec['name'] for spec in self.networks)
        if len(set(self.control_names)) != len(self.control_names):
            raise PolicyLoadError(f'duplicate control names {self.control_names}')
        self.metadata = dict(metadata or {})
        self.n_state, self.n_control = len(self.state_columns), len(self.networks)
        self.lower = np.array([spec['bounds'][0] for spec in self.networks], dtype=np.float64)
        self.upper = np.array([spec['bounds'][1] for spec in self.networks], dtype=np.float64)
        self._build()

    # -- evaluation -------------------------------------------------------------------------------------
    def _build(self) -> None:
        """Fold normalisation (and linear output affine maps) into the weights; merge equal-shaped networks.

        Every layer becomes one matrix acting on [h, 1] (bias as last row, a constant unit carried
        along), networks of equal depth and hidden activation are stacked block-diagonally, so one
        state costs one ``dot`` and one activation per layer.
        """
        groups: dict[tuple, list[int]] = {}
        for i, spec in enumerate(self.networks):
            groups.setdefault((len(spec['weights']), spec['hidden']), []).append(i)
        self._chains = []  # (hidden, [augmented matrices], control indices)
        for (_, hidden), members in groups.items():
            self._chains.append((hidden, _merge([self.networks[i] for i in members], hidden), members))
        tanh = np.array([spec['output'] == 'tanh' for spec in self.networks])
        self._tanh = tanh if tanh.any() else None
        self._tanh_a = np.array([s['output_mean'] for s in self.networks])
        self._tanh_k = np.array([s['output_std'] * s['output_scale'] for s in self.networks])
        self._single = len(self._chains) == 1 and self._chains[0][2] == list(range(self.n_control))
        self._xa = np.ones(self.n_state + 1)
        self._buffers = [[np.empty(m.shape[1]) for m in matrices] for _, matrices, _ in self._chains]
        self._activation = _ACTIVATIONS[self._chains[0][0]] if self._single else None
        self._out = np.empty(self.n_control)
        if self._single:
            matrices = self._chains[0][1]
            self._pairs = tuple(zip(matrices[:-1], self._buffers[0]))
            self._last = matrices[-1]

    def __call__(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=np.float64)
        if state.ndim == 1 and state.shape[0] == self.n_state:
            return self._one(state)
        if state.ndim == 2 and state.shape[1] == self.n_state:
            return self._batch(state)
        raise ValueError(f'state must have shape ({self.n_state},) or (B, {self.n_state}), not {state.shape}')

    def _one(self, state: np.ndarray) -> np.ndarray:
        xa = self._xa
        xa[:-1] = state
        if self._single and self._tanh is None:  # the common case, kept lean: one dot + one op per layer
            dot, h, activation = np.dot, xa, self._activation
            for matrix, buf in self._pairs:
                h = activation(dot(h, matrix, out=buf))
            u = dot(h, self._last, out=self._out)
            np.minimum(u, self.upper, out=u)
            return np.maximum(u, self.lower)  # a fresh array
        u = self._out
        for hidden, matrices, members in self._chains:
            u[members] = _forward(xa, matrices, hidden)
        return self._finish(u).copy()

    def _batch(self, states: np.ndarray) -> np.ndarray:
        xa = np.concatenate([states, np.ones((states.shape[0], 1))], axis=1)
        u = np.empty((states.shape[0], self.n_control))
        for hidden, matrices, members in self._chains:
            u[:, members] = _forward(xa, matrices, hidden)
        return self._finish(u)

    def _finish(self, u: np.ndarray) -> np.ndarray:
        """tanh outputs to control units, then clip to the bounds (in place)."""
        if self._tanh is not None:
            t = self._tanh_a + self._tanh_k * np.tanh(u)
            np.copyto(u, t, where=self._tanh)
        np.minimum(u, self.upper, out=u)
        np.maximum(u, self.lower, out=u)
        return u

    def input_box(self, *, sigmas: float) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of mean ± ``sigmas`` standard deviations of the training states, SI units
        (the widest over the networks): where the policy has seen data."""
        lower = np.min([np.asarray(s['input_mean']) - sigmas * np.asarray(s['input_std']) for s in self.networks], axis=0)
        upper = np.max([np.asarray(s['input_mean']) + sigmas * np.asarray(s['input_std']) for s in self.networks], axis=0)
        return lower, upper

    def __repr__(self) -> str:
        shapes = ', '.join(f'{s["name"]}: {"x".join(map(str, s["layer_sizes"]))} {s["hidden"]}/{s["output"]}'
                           for s in self.networks)
        return f'Policy({self.problem!r}, {shapes})'


def _forward(xa: np.ndarray, matrices: list[np.ndarray], hidden: str) -> np.ndarray:
    act = _ACTIVATIONS[hidden]
    h = xa
    for matrix in matrices[:-1]:
        h = act(h @ matrix)
    return h @ matrices[-1]


def _merge(specs: list[dict], hidden: str) -> list[np.ndarray]:
    """Augmented, block-diagonal layer matrices of networks with equal depth and hidden activation."""
    k = _CONSTANT_PREACTIVATION[hidden]
    constant = float(_ACTIVATIONS[hidden](np.array([k]))[0])  # the constant unit's value after a hidden layer
    depth = len(specs[0]['weights'])
    folded = [_fold(spec) for spec in specs]
    matrices = []
    for layer in range(depth):
        last = layer == depth - 1
        ins = [f[0][layer].shape[0] for f in folded]
        outs = [f[0][layer].shape[1] for f in folded]
        shared_input = layer == 0  # every network reads the same state
        n_in = ins[0] if shared_input else sum(ins)
        n_out = sum(outs)
        matrix = np.zeros((n_in + 1, n_out + (0 if last else 1)))
        row = col = 0
        carried = 1.0 if layer == 0 else constant  # the value of the unit that multiplies the bias row
        for (weights, biases), fan_in, fan_out in zip(folded, ins, outs):
            r0 = 0 if shared_input else row
            matrix[r0:r0 + fan_in, col:col + fan_out] = weights[layer]
            matrix[n_in, col:col + fan_out] = biases[layer] / carried
            row, col = row + fan_in, col + fan_out
        if not last:
            matrix[n_in, n_out] = k / carried  # the constant unit's pre-activation: k again
        matrices.append(np.ascontiguousarray(matrix))
    return matrices


def _fold(spec: dict) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Weights with the input normalisation folded into layer 0, and for non-tanh outputs the output
    affine map folded into the last layer (so that the last layer gives u in control units)."""
    weights = [np.array(w, dtype=np.float64) for w in spec['weights']]
    biases = [np.array(b, dtype=np.float64) for b in spec['biases']]
    mean, std = spec['input_mean'], spec['input_std']
    biases[0] = biases[0] - (mean / std) @ weights[0]
    weights[0] = weights[0] / std[:, None]
    if spec['output'] != 'tanh':
        span = spec['output_std'] * spec['output_scale']
        weights[-1] = weights[-1] * span
        biases[-1] = biases[-1] * span + spec['output_mean']
    return weights, biases


def _check_spec(spec: dict, n_state: int) -> dict:
    """A validated copy of one network entry (numpy arrays float64); PolicyLoadError otherwise."""
    missing = [key for key in (*_SPEC_KEYS, 'weights', 'biases') if key not in spec]
    if missing:
        raise PolicyLoadError(f'network entry lacks {", ".join(missing)}')
    name = str(spec['name'])
    if spec['hidden'] not in HIDDEN or spec['output'] not in OUTPUTS:
        raise PolicyLoadError(f'{name}: unknown activation {spec["hidden"]!r}/{spec["output"]!r}')
    weights = [np.asarray(w, dtype=np.float64) for w in spec['weights']]
    biases = [np.asarray(b, dtype=np.float64) for b in spec['biases']]
    if not weights or len(weights) != len(biases):
        raise PolicyLoadError(f'{name}: {len(weights)} weight matrices but {len(biases)} bias vectors')
    sizes = [n_state] + [w.shape[1] if w.ndim == 2 else -1 for w in weights]
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[0] != sizes[i] or b.shape != (w.shape[1],):
            raise PolicyLoadError(f'{name}: layer {i} has weights {w.shape} and biases {b.shape}, '
                                  f'expected ({sizes[i]}, n) and (n,)')
    if sizes[-1] != 1:
        raise PolicyLoadError(f'{name}: the last layer must have one output, not {sizes[-1]}')
    if 'layer_sizes' in spec and list(spec['layer_sizes']) != sizes:
        raise PolicyLoadError(f'{name}: layer_sizes {list(spec["layer_sizes"])} do not match the weights {sizes}')
    out = {'name': name, 'hidden': spec['hidden'], 'output': spec['output'], 'layer_sizes': sizes,
           'weights': weights, 'biases': biases}
    try:
        out['input_mean'] = np.asarray(spec['input_mean'], dtype=np.float64).reshape(n_state)
        out['input_std'] = np.asarray(spec['input_std'], dtype=np.float64).reshape(n_state)
        for key in ('output_mean', 'output_std', 'output_scale'):
            out[key] = float(spec[key])
        lower, upper = (float(v) for v in spec['bounds'])
    except (TypeError, ValueError) as error:
        raise PolicyLoadError(f'{name}: bad normalisation or bounds: {error}') from None
    out['bounds'] = (lower, upper)
    arrays = [*weights, *biases, out['input_mean'], out['input_std'],
              np.array([out['output_mean'], out['output_std'], out['output_scale']])]
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise PolicyLoadError(f'{name}: non-finite weights or normalisation')
    if np.any(out['input_std'] <= 0) or out['output_std'] <= 0 or out['output_scale'] <= 0:
        raise PolicyLoadError(f'{name}: standard deviations and output scale must be > 0')
    if not lower <= upper:
        raise PolicyLoadError(f'{name}: bounds [{lower}, {upper}] are not ordered')
    return out


# -- files --------------------------------------------------------------------------------------------------
def save_policy(path: str | Path, *, problem: str, state_columns, networks: list[dict], metadata: dict) -> Path:
    """Write a model directory at ``path`` atomically (temp directory, then rename); returns ``path``.

    ``networks``: one dict per control with name, hidden, output, bounds, weights (list of (fan_in,
    fan_out) arrays), biases, input_mean, input_std, output_mean, output_std, output_scale.
    ``metadata`` must be JSON-serialisable.
    """
    path = Path(path)
    state_columns = [str(c) for c in state_columns]
    checked = [_check_spec(spec, len(state_columns)) for spec in networks]
    doc = {
        'format': FORMAT, 'format_version': FORMAT_VERSION, 'problem': str(problem),
        'state_columns': state_columns, 'controls': [spec['name'] for spec in checked],
        'networks': [{
            'name': spec['name'], 'layer_sizes': spec['layer_sizes'], 'hidden': spec['hidden'],
            'output': spec['output'], 'bounds': list(spec['bounds']),
            'input_mean': spec['input_mean'].tolist(), 'input_std': spec['input_std'].tolist(),
            'output_mean': spec['output_mean'], 'output_std': spec['output_std'],
            'output_scale': spec['output_scale'],
        } for spec in checked],
        'metadata': metadata,
    }
    text = json.dumps(doc, indent=1, allow_nan=False)
    arrays = {}
    for spec in checked:
        for i, (w, b) in enumerate(zip(spec['weights'], spec['biases'])):
            arrays[f'{spec["name"]}/W{i}'] = w
            arrays[f'{spec["name"]}/b{i}'] = b
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent))
    try:
        (tmp / MODEL_FILE).write_text(text + '\n')
        with open(tmp / WEIGHTS_FILE, 'wb') as f:
            np.savez(f, **arrays)
        os.chmod(tmp, 0o755)
        replace_directory(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def replace_directory(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, replacing an existing directory ``dst`` (old one moved aside, then removed)."""
    if dst.exists() or dst.is_symlink():
        old = Path(tempfile.mkdtemp(prefix=f'.{dst.name}.', suffix='.old', dir=dst.parent))
        os.replace(dst, old / dst.name)
        try:
            os.replace(src, dst)
        except BaseException:
            os.replace(old / dst.name, dst)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)


def load_policy(path: str | Path) -> Policy:
    """Read a model directory written by :func:`save_policy`; ``PolicyLoadError`` if anything is wrong."""
    path = Path(path)
    if not path.is_dir():
        raise PolicyLoadError(f'{path}: no such model directory')
    try:
        doc = json.loads((path / MODEL_FILE).read_text())
    except FileNotFoundError:
        raise PolicyLoadError(f'{path}: no {MODEL_FILE}') from None
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise PolicyLoadError(f'{path / MODEL_FILE}: not valid JSON: {error}') from None
    if not isinstance(doc, dict) or doc.get('format') != FORMAT:
        raise PolicyLoadError(f'{path / MODEL_FILE}: not a {FORMAT} file')
    if doc.get('format_version') != FORMAT_VERSION:
        raise PolicyLoadError(f'{path / MODEL_FILE}: format version {doc.get("format_version")!r} '
                              f'is not supported (expected {FORMAT_VERSION})')
    try:
        entries, state_columns, problem = doc['networks'], doc['state_columns'], doc['problem']
        if doc.get('controls', [e['name'] for e in entries]) != [e['name'] for e in entries]:
            raise PolicyLoadError(f'{path / MODEL_FILE}: controls do not match the networks')
    except (KeyError, TypeError) as error:
        raise PolicyLoadError(f'{path / MODEL_FILE}: missing or malformed field {error}') from None
    try:
        with np.load(path / WEIGHTS_FILE, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except FileNotFoundError:
        raise PolicyLoadError(f'{path}: no {WEIGHTS_FILE}') from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise PolicyLoadError(f'{path / WEIGHTS_FILE}: unreadable (corrupt?): {error}') from None
    for key, array in arrays.items():  # text or complex numbers would be converted, not refused, further on
        if array.dtype.kind not in 'fiub':
            raise PolicyLoadError(f'{path / WEIGHTS_FILE}: {key} holds {array.dtype} values, not real numbers')
    networks = []
    for entry in entries:
        try:
            name = entry['name']
            depth = len(entry['layer_sizes']) - 1
            weights = [arrays[f'{name}/W{i}'] for i in range(depth)]
            biases = [arrays[f'{name}/b{i}'] for i in range(depth)]
        except (KeyError, TypeError) as error:
            raise PolicyLoadError(f'{path}: weights of a network are missing: {error}') from None
        networks.append({**entry, 'weights': weights, 'biases': biases})
    try:
        return Policy(problem=problem, state_columns=state_columns, networks=networks, metadata=doc.get('metadata'))
    except PolicyLoadError as error:
        raise PolicyLoadError(f'{path}: {error}') from None
    except (TypeError, ValueError, KeyError, AttributeError) as error:  # a field of the wrong type or shape
        raise PolicyLoadError(f'{path / MODEL_FILE}: malformed model: {error!r}') from None


def check_one_state(state, *, what: str) -> None:
    """ValueError unless ``state`` is one state (n,): the wrappers that keep state over a landing, or fly one state
    at a time, refuse a batch (``what`` names the wrapper in the message)."""
    if np.ndim(state) != 1:
        raise ValueError(f'{what} flies one state (n,) at a time, not an array of shape {np.shape(state)}')
