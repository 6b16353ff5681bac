"""Guidance step of the exported C policy (gcc -O3 -march=native) beside the numpy step, on the same states.

The C step is timed in a C loop: each call's state waits on the previous call's control (x0 + 0·u), so the
calls do not overlap, as in a control loop. Prints the median times and their ratio, side by side in one run,
and how far the C and the ONNX (onnxruntime) controls lie from the numpy policy's on those 10,000 states in A
(|Δu| / max(|u|, the control's range)):
    .venv/bin/python bench/export_step.py [--problem quad-qc] [--model DIR]
"""
from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from guidance_step import median_time, step_arguments  # bench/ is on the path of a bench script

CFLAGS = ('-std=c99', '-O3', '-march=native')
_DRIVER = r'''
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "lander_policy.h"

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    int n_states = atoi(argv[2]), rounds = atoi(argv[3]), calls = atoi(argv[4]);
    double *states = malloc(sizeof(double) * LANDER_POLICY_N_STATE * n_states);
    double *times = malloc(sizeof(double) * rounds);
    FILE *f = fopen(argv[1], "rb");
    if (!f || fread(states, sizeof(double) * LANDER_POLICY_N_STATE, n_states, f) != (size_t)n_states)
        return 1;
    fclose(f);
    FILE *out = fopen(argv[5], "wb"); /* the controls of every state, once */
    for (int k = 0; k < n_states; ++k) {
        double control[LANDER_POLICY_N_CONTROL];
        lander_policy(states + LANDER_POLICY_N_STATE * k, control);
        if (!out || fwrite(control, sizeof(double), LANDER_POLICY_N_CONTROL, out) != LANDER_POLICY_N_CONTROL)
            return 1;
    }
    fclose(out);
    double x[LANDER_POLICY_N_STATE], u[LANDER_POLICY_N_CONTROL] = {0.0}, sum = 0.0;
    for (int r = 0; r < rounds; ++r) {
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (int k = 0; k < calls; ++k) {
            const double *s = states + LANDER_POLICY_N_STATE * (k % n_states);
            for (int i = 0; i < LANDER_POLICY_N_STATE; ++i)
                x[i] = s[i];
            x[0] += 0.0 * u[0]; /* the next state waits on this control */
            lander_policy(x, u);
            sum += u[LANDER_POLICY_N_CONTROL - 1];
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        times[r] = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / calls;
    }
    qsort(times, rounds, sizeof(double), by_value);
    printf("%.6f %.17g\n", times[rounds / 2], sum);
    return 0;
}
'''


def run_c(*, policy, states: np.ndarray, work: Path, rounds: int, calls: int) -> tuple[float, np.ndarray]:
    """(median over ``rounds`` of the mean time [ns] of ``calls`` chained calls, the controls of ``states``)
    of the exported C policy."""
    from lander_guidance.learning.export import C_SOURCE, write_c

    write_c(policy, directory=work)
    (work / 'driver.c').write_text(_DRIVER)
    (work / 'states.bin').write_bytes(np.ascontiguousarray(states, dtype=np.float64).tobytes())
    binary = work / 'driver'
    subprocess.run(['gcc', *CFLAGS, '-o', str(binary), str(work / 'driver.c'), str(work / C_SOURCE), '-lm'],
                   check=True)
    output = subprocess.run([str(binary), str(work / 'states.bin'), str(len(states)), str(rounds), str(calls),
                             str(work / 'controls.bin')], check=True, capture_output=True, text=True).stdout.split()
    controls = np.fromfile(work / 'controls.bin', dtype=np.float64).reshape(len(states), policy.n_control)
    return float(output[0]), controls


def largest_difference(got: np.ndarray, *, policy, states: np.ndarray) -> float:
    """max |got - u| / max(|u|, upper - lower) against the numpy policy's controls u."""
    expected = policy(states)
    return float(np.max(np.abs(got - expected) / np.maximum(np.abs(expected), policy.upper - policy.lower)))


def run(*, problem_name: str, model_dir: Path | None, seed: int) -> dict:
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    policy = load_policy(model_dir or default_model_dir(problem_name))
    import onnxruntime

    from lander_guidance.learning.export import ONNX_INPUT, write_onnx

    rng = np.random.default_rng(seed)
    states = rng.uniform(problem.model.initial_area_lower, problem.model.initial_area_upper,
                         size=(10_000, problem.model.n_state))
    with tempfile.TemporaryDirectory() as tmp:
        c_ns, c_controls = run_c(policy=policy, states=states, work=Path(tmp), rounds=21, calls=200_000)
        session = onnxruntime.InferenceSession(str(write_onnx(policy, path=Path(tmp) / 'policy.onnx')))
        onnx_controls = session.run(None, {ONNX_INPUT: states})[0]
    cycle = iter(np.tile(states, (5, 1)))
    policy(states[0])
    numpy_s = median_time(lambda: policy(next(cycle)), repeat=21, number=2000)
    compiler = subprocess.run(['gcc', '--version'], capture_output=True, text=True).stdout.splitlines()[0]
    return {'problem': problem_name, 'layer_sizes': [s['layer_sizes'] for s in policy.networks],
            'c_step_us': c_ns * 1e-3, 'numpy_step_us': numpy_s * 1e6, 'numpy_over_c': numpy_s * 1e9 / c_ns,
            'compiler': compiler, 'cflags': ' '.join(CFLAGS), 'states': len(states),
            'c_difference': largest_difference(c_controls, policy=policy, states=states),
            'onnx_difference': largest_difference(onnx_controls, policy=policy, states=states),
            'onnxruntime': onnxruntime.__version__}


def main() -> None:
    args = step_arguments(__doc__.splitlines()[0])
    result = run(problem_name=args.problem, model_dir=args.model, seed=args.seed)
    print(f"guidance step, exported C ({result['cflags']}): {result['c_step_us']:.3f} us median (goal <= 1 us)")
    print(f"guidance step, numpy:                  {result['numpy_step_us']:.2f} us median  "
          f"-> {result['numpy_over_c']:.3g} x the C step")
    print(f"against the numpy policy on {result['states']} states in A: C {result['c_difference']:.2g}, "
          f"ONNX (onnxruntime {result['onnxruntime']}) {result['onnx_difference']:.2g} of max(|u|, range)")
    print(json.dumps(result))


if __name__ == '__main__':
    main()
