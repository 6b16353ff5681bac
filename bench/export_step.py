"""Guidance step of the exported C policy (gcc -O3 -march=native) beside the numpy step, on the same states.

The C step is timed in a C loop: each call's state waits on the previous call's control (x0 + 0·u), so the
calls do not overlap, as in a control loop. Prints the median times and their ratio, side by side in one run:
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


def c_step_ns(*, policy, states: np.ndarray, work: Path, rounds: int, calls: int) -> float:
    """Median over ``rounds`` of the mean time [ns] of ``calls`` chained calls of the exported C policy."""
    from lander_guidance.learning.export import C_SOURCE, write_c

    write_c(policy, directory=work)
    (work / 'driver.c').write_text(_DRIVER)
    (work / 'states.bin').write_bytes(np.ascontiguousarray(states, dtype=np.float64).tobytes())
    binary = work / 'driver'
    subprocess.run(['gcc', *CFLAGS, '-o', str(binary), str(work / 'driver.c'), str(work / C_SOURCE), '-lm'],
                   check=True)
    output = subprocess.run([str(binary), str(work / 'states.bin'), str(len(states)), str(rounds), str(calls)],
                            check=True, capture_output=True, text=True).stdout.split()
    return float(output[0])


def run(*, problem_name: str, model_dir: Path | None, seed: int) -> dict:
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    policy = load_policy(model_dir or default_model_dir(problem_name))
    rng = np.random.default_rng(seed)
    states = rng.uniform(problem.model.initial_area_lower, problem.model.initial_area_upper,
                         size=(1000, problem.model.n_state))
    with tempfile.TemporaryDirectory() as tmp:
        c_ns = c_step_ns(policy=policy, states=states, work=Path(tmp), rounds=21, calls=200_000)
    cycle = iter(np.tile(states, (50, 1)))
    policy(states[0])
    numpy_s = median_time(lambda: policy(next(cycle)), repeat=21, number=2000)
    compiler = subprocess.run(['gcc', '--version'], capture_output=True, text=True).stdout.splitlines()[0]
    return {'problem': problem_name, 'layer_sizes': [s['layer_sizes'] for s in policy.networks],
            'c_step_us': c_ns * 1e-3, 'numpy_step_us': numpy_s * 1e6, 'numpy_over_c': numpy_s * 1e9 / c_ns,
            'compiler': compiler, 'cflags': ' '.join(CFLAGS)}


def main() -> None:
    args = step_arguments(__doc__.splitlines()[0])
    result = run(problem_name=args.problem, model_dir=args.model, seed=args.seed)
    print(f"guidance step, exported C ({result['cflags']}): {result['c_step_us']:.3f} us median (goal <= 1 us)")
    print(f"guidance step, numpy:                  {result['numpy_step_us']:.2f} us median  "
          f"-> {result['numpy_over_c']:.3g} x the C step")
    print(json.dumps(result))


if __name__ == '__main__':
    main()
