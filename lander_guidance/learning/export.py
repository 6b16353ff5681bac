"""A policy as an ONNX graph or as C99 source, for use outside Python (a flight computer, an inference runtime).

Both compute what :class:`~lander_guidance.learning.policy.Policy` computes, network by network, in float64:
``x_n = (x - input_mean) / input_std``; hidden layers ``h = g(h·W + b)`` (``g`` relu, tanh, or softplus
log(1 + e^z) - log 2); ``z = h·W_L + b_L``;
``u = output_mean + output_std·output_scale·g_out(z)`` (``g_out`` tanh for a 'tanh' output, else the identity);
then ``u`` clipped to the control's bounds. The state is in SI units in the order of ``policy.state_columns``,
the control in the order of ``policy.control_names``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lander_guidance.learning.policy import Policy

FORMATS = ('onnx', 'c')
ONNX_OPSET = 17
ONNX_IR_VERSION = 8  # the IR version of opset 17: readable by runtimes from onnxruntime 1.13 on
ONNX_INPUT, ONNX_OUTPUT = 'state', 'control'
C_HEADER, C_SOURCE = 'lander_policy.h', 'lander_policy.c'
C_FUNCTION = 'lander_policy'


def _output_span(spec: dict) -> float:
    """Control units per unit of the network's last layer (before ``g_out``)."""
    return spec['output_std'] * spec['output_scale']


# -- ONNX -----------------------------------------------------------------------------------------------------
def onnx_model(policy: Policy, *, source: str = ''):
    """The policy as an ``onnx.ModelProto`` (opset 17, float64): input ``state`` (batch, n_state) in SI units,
    output ``control`` (batch, n_control) clipped to the bounds. Checked with ``onnx.checker``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    initializers: list = []
    nodes: list = []

    def constant(name: str, value) -> str:
        initializers.append(numpy_helper.from_array(np.asarray(value, dtype=np.float64), name=name))
        return name

    def node(op: str, inputs: list[str], output: str, **attributes) -> str:
        nodes.append(helper.make_node(op, inputs, [output], name=output, **attributes))
        return output

    controls = []
    for spec in policy.networks:
        c = spec['name']
        h = node('Sub', [ONNX_INPUT, constant(f'{c}/input_mean', spec['input_mean'][None, :])], f'{c}/centred')
        h = node('Div', [h, constant(f'{c}/input_std', spec['input_std'][None, :])], f'{c}/normalised')
        depth = len(spec['weights'])
        for i, (w, b) in enumerate(zip(spec['weights'], spec['biases'])):
            h = node('MatMul', [h, constant(f'{c}/W{i}', w)], f'{c}/matmul{i}')
            h = node('Add', [h, constant(f'{c}/b{i}', b)], f'{c}/z{i}')
            if i < depth - 1 and spec['hidden'] == 'softplus':  # max(z, 0) + log(1 + e^-|z|) - log 2, in float64
                tail = node('Exp', [node('Neg', [node('Abs', [h], f'{c}/abs{i}')], f'{c}/neg{i}')], f'{c}/exp{i}')
                tail = node('Log', [node('Add', [tail, constant(f'{c}/one{i}', [1.0])], f'{c}/onep{i}')], f'{c}/log{i}')
                h = node('Add', [node('Relu', [h], f'{c}/relu{i}'), tail], f'{c}/softplus{i}')
                h = node('Sub', [h, constant(f'{c}/log2_{i}', [np.log(2.0)])], f'{c}/h{i}')
            elif i < depth - 1:
                h = node('Relu' if spec['hidden'] == 'relu' else 'Tanh', [h], f'{c}/h{i}')
        if spec['output'] == 'tanh':
            h = node('Tanh', [h], f'{c}/tanh')
        h = node('Mul', [h, constant(f'{c}/span', [_output_span(spec)])], f'{c}/scaled')
        controls.append(node('Add', [h, constant(f'{c}/output_mean', [spec['output_mean']])], f'{c}/unclipped'))
    u = node('Concat', controls, 'unclipped', axis=1)
    u = node('Min', [u, constant('upper', policy.upper[None, :])], 'below_upper')
    node('Max', [u, constant('lower', policy.lower[None, :])], ONNX_OUTPUT)
    graph = helper.make_graph(
        nodes, f'lander_policy_{policy.problem}',
        [helper.make_tensor_value_info(ONNX_INPUT, TensorProto.DOUBLE, ['batch', policy.n_state])],
        [helper.make_tensor_value_info(ONNX_OUTPUT, TensorProto.DOUBLE, ['batch', policy.n_control])],
        initializer=initializers,
        doc_string=f'state ({", ".join(policy.state_columns)}), SI units -> control '
                   f'({", ".join(policy.control_names)}), clipped to its bounds')
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid('', ONNX_OPSET)],
                              ir_version=ONNX_IR_VERSION, producer_name='lander_guidance',
                              doc_string=f'guidance policy of {policy.problem}' + (f' ({source})' if source else ''))
    helper.set_model_props(model, {'problem': policy.problem, 'state_columns': ','.join(policy.state_columns),
                                   'controls': ','.join(policy.control_names)})
    onnx.checker.check_model(model, full_check=True)
    return model


def write_onnx(policy: Policy, *, path: Path, source: str = '') -> Path:
    """Write :func:`onnx_model` to the file ``path``; returns ``path``."""
    path = Path(path)
    path.write_bytes(onnx_model(policy, source=source).SerializeToString())
    return path


# -- C99 ------------------------------------------------------------------------------------------------------
def _c_array(name: str, values: np.ndarray) -> str:
    """``static const double name[...] = {...};`` with every value printed to round-trip exactly (%.17g)."""
    values = np.asarray(values, dtype=np.float64)
    dims = ''.join(f'[{n}]' for n in values.shape)

    def body(a: np.ndarray, indent: str) -> str:
        if a.ndim == 1:
            return '{' + ', '.join(f'{float(v):.17g}' for v in a) + '}'
        inner = indent + '    '
        return '{\n' + ',\n'.join(inner + body(row, inner) for row in a) + '\n' + indent + '}'

    return f'static const double {name}{dims} = {body(values, "")};\n'


def _c_network(spec: dict, index: int) -> tuple[str, str]:
    """(constants, function) of one control's network: ``static double control_<index>(const double *state)``."""
    p = f'n{index}'  # constant names stay valid C whatever the control is called
    constants = [f'/* {spec["name"]}: {" x ".join(map(str, spec["layer_sizes"]))}, {spec["hidden"]} hidden, '
                 f'{spec["output"]} output */\n',
                 _c_array(f'{p}_input_mean', spec['input_mean']), _c_array(f'{p}_input_std', spec['input_std'])]
    for i, (w, b) in enumerate(zip(spec['weights'], spec['biases'])):
        constants += [_c_array(f'{p}_w{i}', w), _c_array(f'{p}_b{i}', b)]
    sizes = spec['layer_sizes']
    activation = {'relu': 'relu', 'tanh': 'tanh_all', 'softplus': 'softplus_all'}[spec['hidden']]
    lines = [f'static double control_{index}(const double *state)', '{',
             f'    double a[{max(sizes)}], b[{max(sizes)}];',
             f'    for (int i = 0; i < {sizes[0]}; ++i)',
             f'        a[i] = (state[i] - {p}_input_mean[i]) / {p}_input_std[i];']
    src, dst = 'a', 'b'
    for i in range(len(spec['weights'])):
        lines.append(f'    dense({sizes[i]}, {sizes[i + 1]}, {src}, &{p}_w{i}[0][0], {p}_b{i}, {dst});')
        if i < len(spec['weights']) - 1:
            lines.append(f'    {activation}({sizes[i + 1]}, {dst});')
        src, dst = dst, src
    z = f'{src}[0]'
    g = f'tanh({z})' if spec['output'] == 'tanh' else z
    lines += [f'    return {float(spec["output_mean"]):.17g} + {_output_span(spec):.17g} * {g};', '}']
    return ''.join(constants), '\n'.join(lines) + '\n'


_C_KERNELS = '''/* out = b + in . w, w row-major (n_in x n_out): the inner loop runs along the outputs */
static inline void dense(int n_in, int n_out, const double *restrict in, const double *restrict w,
                         const double *restrict b, double *restrict out)
{
    for (int j = 0; j < n_out; ++j)
        out[j] = b[j];
    for (int i = 0; i < n_in; ++i)
        for (int j = 0; j < n_out; ++j)
            out[j] += in[i] * w[i * n_out + j];
}

static inline void relu(int n, double *h)
{
    for (int j = 0; j < n; ++j)
        h[j] = h[j] < 0.0 ? 0.0 : h[j]; /* a NaN stays NaN */
}

static inline void tanh_all(int n, double *h)
{
    for (int j = 0; j < n; ++j)
        h[j] = tanh(h[j]);
}

/* log(1 + e^z) - log 2, without overflow: max(z, 0) + log1p(e^-|z|) - log 2 */
static inline void softplus_all(int n, double *h)
{
    for (int j = 0; j < n; ++j)
        h[j] = (h[j] > 0.0 ? h[j] : 0.0) + log1p(exp(-fabs(h[j]))) - 0.69314718055994531;
}
'''


def c_sources(policy: Policy, *, source: str = '') -> dict[str, str]:
    """{file name: text} of ``lander_policy.h`` and ``lander_policy.c`` (C99, libm only, no allocation, the
    weights as ``static const double``): ``void lander_policy(const double *state, double *control)``."""
    guard = 'LANDER_POLICY_H'
    origin = f' ({source})' if source else ''
    header = f'''/* Guidance policy of {policy.problem}{origin}, written by lander export. */
#ifndef {guard}
#define {guard}

#define LANDER_POLICY_N_STATE {policy.n_state}
#define LANDER_POLICY_N_CONTROL {policy.n_control}

#ifdef __cplusplus
extern "C" {{
#endif

/* state[{policy.n_state}]: {", ".join(policy.state_columns)} (SI units);
 * control[{policy.n_control}]: {", ".join(policy.control_names)}, clipped to their bounds.
 * Reentrant, no allocation. A NaN in the state gives NaN controls: check the state first. */
void {C_FUNCTION}(const double *state, double *control);

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
'''
    parts = [f'/* Guidance policy of {policy.problem}{origin}, written by lander export: C99, libm only. */\n'
             f'#include "{C_HEADER}"\n\n#include <math.h>\n\n',
             f'static const double lower[{policy.n_control}] = {{'
             + ', '.join(f'{v:.17g}' for v in policy.lower) + '};\n',
             f'static const double upper[{policy.n_control}] = {{'
             + ', '.join(f'{v:.17g}' for v in policy.upper) + '};\n\n']
    functions = []
    for index, spec in enumerate(policy.networks):
        constants, function = _c_network(spec, index)
        parts.append(constants + '\n')
        functions.append(function)
    parts += [_C_KERNELS, '\n', '\n'.join(functions), '\n',
              f'void {C_FUNCTION}(const double *state, double *control)\n{{\n']
    for index in range(policy.n_control):
        parts += [f'    double u{index} = control_{index}(state);\n',
                  f'    u{index} = u{index} > upper[{index}] ? upper[{index}] : u{index};\n',
                  f'    control[{index}] = u{index} < lower[{index}] ? lower[{index}] : u{index};\n']
    parts.append('}\n')
    return {C_HEADER: header, C_SOURCE: ''.join(parts)}


def write_c(policy: Policy, *, directory: Path, source: str = '') -> list[Path]:
    """Write :func:`c_sources` into ``directory`` (created); returns the two paths."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise NotADirectoryError(20, 'not a directory (the C export is a directory)', str(directory))
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in c_sources(policy, source=source).items():
        (directory / name).write_text(text)
        paths.append(directory / name)
    return paths


def export_policy(*, model_dir: Path, fmt: str, out: Path) -> list[Path]:
    """Export the model directory ``model_dir`` as ``fmt`` ('onnx': the file ``out``; 'c': ``lander_policy.h``
    and ``lander_policy.c`` in the directory ``out``); returns the written paths.

    :raises PolicyLoadError: ``model_dir`` is not a usable model directory.
    :raises ValueError: an unknown format.
    :raises OSError: ``out`` cannot be written.
    """
    from lander_guidance.learning.policy import load_policy

    if fmt not in FORMATS:
        raise ValueError(f'unknown format {fmt!r}: one of {", ".join(FORMATS)}')
    model_dir, out = Path(model_dir), Path(out)
    policy = load_policy(model_dir)
    source = model_dir.resolve().name
    if fmt == 'onnx':
        if out.is_dir():
            raise IsADirectoryError(21, 'is a directory (the ONNX export is one file)', str(out))
        return [write_onnx(policy, path=out, source=source)]
    return write_c(policy, directory=out, source=source)
