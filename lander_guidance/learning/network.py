"""Feed-forward network for one control variable (paper, "DNN architecture"), in torch.

A :class:`ControlNetwork` maps a state in SI units to one control in its own units::

    x_n = (x - input_mean) / input_std                     # normalised input
    y   = g_out(W_L · g(... g(W_0 · x_n + b_0) ...) + b_L)  # hidden g: relu | tanh | softplus

``softplus`` is log(1 + e^z) - log 2, shifted so that g(0) = 0 (the same networks as with the plain softplus,
the shift being a bias of the next layer, but its units start centred: with all-positive units the output of
a fresh network moved as one, and a bounded output could leave its bounds for every pair at once and stop
learning).
    u   = output_mean + output_std * output_scale * y

``g_out`` and ``output_scale`` depend on the output type:

- ``linear``:  g_out(z) = z, output_scale = 1.
- ``bounded``: g_out(z) = clamp(z, m, M) with m, M the control bounds expressed in the normalised
  target units ((bound - output_mean) / output_std); i.e. the paper's bounded linear
  max(m, min(M, ·)) applied in control units (hardtanh-like: zero gradient outside the bounds).
  output_scale = 1.
- ``tanh``:    g_out(z) = tanh(z); the normalised training targets t = (u - mean) / std are divided by
  output_scale = max |t| over the training targets, so that they span [-1, 1] (paper: "scaled to the
  range of the function").

Training minimises the squared error between ``y`` and the target in those units
(``(u - output_mean) / (output_std * output_scale)``), see :meth:`ControlNetwork.target`.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from lander_guidance.learning.policy import HIDDEN, OUTPUTS

# Xavier/Glorot uniform: a = sqrt(beta / (fan_in + fan_out)); beta 12 for ReLU and softplus (a smooth ReLU),
# 6 for tanh and linear units
XAVIER_BETA = {'relu': 12.0, 'softplus': 12.0, 'tanh': 6.0, 'linear': 6.0, 'bounded': 6.0}
_LOG_2 = math.log(2.0)
_TORCH_ACTIVATIONS = {'relu': torch.relu, 'tanh': torch.tanh,
                      'softplus': lambda z: torch.nn.functional.softplus(z, threshold=40.0) - _LOG_2}


def normalisation(*, states: np.ndarray, control: np.ndarray, output: str,
                  bounds: tuple[float, float]) -> dict:
    """Mean/std of the inputs (n_state,) and of one control (scalar), and the output scale.

    Constant columns get std 1 (no division by zero). For ``tanh`` the scale is the largest
    |normalised target| (targets then span [-1, 1]); 1 otherwise.
    """
    states = np.asarray(states, dtype=np.float64)
    control = np.asarray(control, dtype=np.float64).reshape(-1)
    input_mean = states.mean(axis=0)
    input_std = states.std(axis=0)
    input_std = np.where(input_std > 1e-12, input_std, 1.0)
    output_mean = float(control.mean())
    output_std = float(control.std())
    if not output_std > 1e-12:
        output_std = 1.0
    scale = 1.0
    if output == 'tanh':
        scale = float(np.max(np.abs((control - output_mean) / output_std)))
        if not scale > 1e-12:
            scale = 1.0
    return {'input_mean': input_mean, 'input_std': input_std, 'output_mean': output_mean,
            'output_std': output_std, 'output_scale': scale, 'bounds': (float(bounds[0]), float(bounds[1]))}


class ControlNetwork(nn.Module):
    """MLP for one control: ``layers`` hidden layers of ``units`` units, normalisation included.

    ``forward(x)`` takes states in SI units (B, n_inputs) and returns the control (B,) in its units,
    without clipping for ``linear``/``tanh`` (the numpy ``Policy`` clips to the bounds).
    """

    def __init__(self, *, name: str, n_inputs: int, layers: int, units: int, hidden: str, output: str,
                 input_mean, input_std, output_mean: float, output_std: float, output_scale: float,
                 bounds: tuple[float, float]) -> None:
        super().__init__()
        if hidden not in HIDDEN:
            raise ValueError(f'hidden activation must be one of {HIDDEN}, not {hidden!r}')
        if output not in OUTPUTS:
            raise ValueError(f'output activation must be one of {OUTPUTS}, not {output!r}')
        if layers < 1 or units < 1:
            raise ValueError('layers and units must be >= 1')
        self.name, self.hidden, self.output = name, hidden, output
        self.bounds = (float(bounds[0]), float(bounds[1]))
        sizes = [n_inputs] + [units] * layers + [1]
        self.linears = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.register_buffer('input_mean', torch.as_tensor(np.asarray(input_mean, dtype=np.float64)))
        self.register_buffer('input_std', torch.as_tensor(np.asarray(input_std, dtype=np.float64)))
        self.output_mean, self.output_std, self.output_scale = float(output_mean), float(output_std), float(output_scale)
        # the bounds in the units of y (used by the 'bounded' output)
        span = self.output_std * self.output_scale
        self.y_bounds = ((self.bounds[0] - self.output_mean) / span, (self.bounds[1] - self.output_mean) / span)
        self.reset_parameters()

    @property
    def layer_sizes(self) -> list[int]:
        return [self.linears[0].in_features] + [lin.out_features for lin in self.linears]

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Xavier uniform weights U[-a, a], a = sqrt(β / (fan_in + fan_out)), β by unit type; biases 0."""
        last = len(self.linears) - 1
        for i, lin in enumerate(self.linears):
            beta = XAVIER_BETA[self.output if i == last else self.hidden]
            a = math.sqrt(beta / (lin.in_features + lin.out_features))
            with torch.no_grad():
                lin.weight.uniform_(-a, a, generator=generator)
                lin.bias.zero_()

    def forward_normalised(self, x_n: torch.Tensor) -> torch.Tensor:
        """y (B,) from normalised inputs (B, n_inputs): the quantity fitted to :meth:`target`."""
        act = _TORCH_ACTIVATIONS[self.hidden]
        h = x_n
        for lin in self.linears[:-1]:
            h = act(lin(h))
        y = self.linears[-1](h).squeeze(-1)
        if self.output == 'tanh':
            return torch.tanh(y)
        if self.output == 'bounded':
            return torch.clamp(y, self.y_bounds[0], self.y_bounds[1])
        return y

    def normalise_input(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.input_mean.to(x.dtype)) / self.input_std.to(x.dtype)

    def target(self, u: torch.Tensor) -> torch.Tensor:
        """Control values (B,) in control units -> training targets in the units of y."""
        return (u - self.output_mean) / (self.output_std * self.output_scale)

    def denormalise(self, y: torch.Tensor) -> torch.Tensor:
        return self.output_mean + self.output_std * self.output_scale * y

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.denormalise(self.forward_normalised(self.normalise_input(x)))

    def to_spec(self) -> dict:
        """The network as numpy arrays and plain values, the ``networks`` entry of ``save_policy``.

        Weights are stored as (fan_in, fan_out) so that a layer is ``h @ W + b``.
        """
        return {
            'name': self.name, 'hidden': self.hidden, 'output': self.output, 'bounds': list(self.bounds),
            'layer_sizes': self.layer_sizes,
            'weights': [lin.weight.detach().double().numpy().T.copy() for lin in self.linears],
            'biases': [lin.bias.detach().double().numpy().copy() for lin in self.linears],
            'input_mean': self.input_mean.double().numpy().copy(),
            'input_std': self.input_std.double().numpy().copy(),
            'output_mean': self.output_mean, 'output_std': self.output_std, 'output_scale': self.output_scale,
        }

    @classmethod
    def from_spec(cls, spec: dict) -> ControlNetwork:
        """A network with the weights and normalisation of a ``to_spec``/policy entry (float32 parameters)."""
        weights = [np.asarray(w, dtype=np.float64) for w in spec['weights']]
        units = weights[0].shape[1]
        net = cls(name=spec['name'], n_inputs=weights[0].shape[0], layers=len(weights) - 1, units=units,
                  hidden=spec['hidden'], output=spec['output'], input_mean=spec['input_mean'],
                  input_std=spec['input_std'], output_mean=spec['output_mean'], output_std=spec['output_std'],
                  output_scale=spec['output_scale'], bounds=tuple(spec['bounds']))
        if [w.shape for w in weights] != [(a, b) for a, b in zip(net.layer_sizes[:-1], net.layer_sizes[1:])]:
            raise ValueError('only networks with equal hidden widths can be rebuilt')
        with torch.no_grad():
            for lin, w, b in zip(net.linears, weights, spec['biases']):
                lin.weight.copy_(torch.as_tensor(w.T))
                lin.bias.copy_(torch.as_tensor(np.asarray(b, dtype=np.float64)))
            net.input_mean.copy_(torch.as_tensor(np.asarray(spec['input_mean'], dtype=np.float64)))
            net.input_std.copy_(torch.as_tensor(np.asarray(spec['input_std'], dtype=np.float64)))
        return net
