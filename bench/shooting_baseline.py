"""The generator's warm-started solve against a plain baseline of the same multiple shooting, side by side.

Baseline: the same unknowns z = (t_f, λ0, y_1, …, y_{N-1}) and the same residual as ``MultipleShooting``
(model units: continuity at the inner nodes, the fixed final states and the costates of the free ones,
H(t_f) = 0), but each segment integrated by scipy ``solve_ivp`` (DOP853, rtol = atol = 1e-10, no event
handling) on the model's plain-Python ``augmented_rhs``, and solved by ``scipy.optimize.root`` (MINPACK
hybrid method, its own finite-difference Jacobian). Both start every step of a random walk from the same
warm guess (``IndirectSolver.warm_guess`` of the previous solution), as dataset generation does.

Verification. Ours: the generator's acceptance criteria (``IndirectSolver.criteria``), as for a stored
trajectory. Baseline: its unknowns must give our residual (``MultipleShooting.residual``, fixed-step RK4)
a max-norm below ``--verify-residual`` (1e-6) and pass the same acceptance criteria once sampled. The figure
of merit is the mean time per verified trajectory (total time / verified count), baseline over ours; a
baseline solve that runs past ``--baseline-limit-s`` is stopped and counted, unverified, at the time spent.

    .venv/bin/python bench/shooting_baseline.py [--problem quad-qc] [--steps 5] [--seed 3]
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root


class _OverBudget(Exception):
    pass


class BaselineShooting:
    """``MultipleShooting``'s residual, its segments integrated by ``solve_ivp`` on the plain-Python model."""

    def __init__(self, shooting) -> None:
        self.shooting = shooting
        self.model = shooting.model
        self.alpha = shooting.alpha
        self.segments = shooting.config.segments
        self.dim = 2 * shooting.n
        self.evaluations = 0
        self.deadline = math.inf

    def _rhs(self, _t, y):
        out = np.empty(self.dim)
        self.model.augmented_rhs(y, self.alpha, out)
        return out

    def segment_ends(self, nodes: np.ndarray, final_time: float) -> np.ndarray:
        h = final_time / self.segments
        ends = np.empty_like(nodes)
        for seg, node in enumerate(nodes):
            solution = solve_ivp(self._rhs, (0.0, h), node, method='DOP853', rtol=1e-10, atol=1e-10)
            ends[seg] = solution.y[:, -1] if solution.success else np.nan
        return ends

    def residual(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """The residual of ``MultipleShooting`` at z, for the model-unit initial state x0."""
        if time.perf_counter() > self.deadline:
            raise _OverBudget
        self.evaluations += 1
        s = self.shooting
        final_time, nodes = s.unpack(z, x0)
        if not (np.isfinite(final_time) and final_time > 0.0 and np.all(np.isfinite(nodes))):
            return np.full(z.shape[0], 1e6)
        ends = self.segment_ends(nodes, final_time)
        if not np.all(np.isfinite(ends)):
            return np.full(z.shape[0], 1e6)
        defects = (ends[:-1] - nodes[1:]).ravel()
        terminal = ends[-1, s.terminal_rows] - s.terminal_values
        hamiltonian = s.kernels.hamiltonian(np.ascontiguousarray(ends[-1]), s.alpha)
        return np.concatenate((defects, terminal, [hamiltonian]))

    def solve(self, z0: np.ndarray, x0: np.ndarray, *, xtol: float | None, epsfcn: float | None,
              limit_s: float) -> tuple[np.ndarray | None, dict]:
        """``root(method='hybr')`` from z0; (z, info), z None when stopped by the time limit."""
        self.evaluations = 0
        self.deadline = time.perf_counter() + limit_s
        options = {}
        if xtol is not None:
            options['xtol'] = xtol
        if epsfcn is not None:
            options['epsfcn'] = epsfcn
        try:
            result = root(self.residual, z0, args=(x0,), method='hybr', options=options)
        except _OverBudget:
            return None, {'success': False, 'message': f'stopped after {limit_s:g} s', 'nfev': self.evaluations}
        finally:
            self.deadline = math.inf
        return result.x, {'success': bool(result.success), 'message': str(result.message),
                          'nfev': int(result.nfev)}


def _baseline_verdict(solver, x_si: np.ndarray, z: np.ndarray | None, limit: float) -> tuple[bool, float, str]:
    """(verified, our residual max-norm, reason) for the baseline's unknowns z."""
    from lander_guidance.optimal.solution import OptimalSolution

    if z is None:
        return False, float('nan'), 'stopped'
    shooting = solver.shooting
    x0 = shooting.model.to_model_units(x_si)
    norm = float(np.abs(shooting.residual(z, x0)).max())
    if not norm < limit:
        return False, norm, f'our residual {norm:.2g}'
    final_time, nodes = shooting.unpack(z, x0)
    candidate = OptimalSolution(problem=solver.problem.name, converged=True, message='baseline',
                                initial_state=np.asarray(x_si, dtype=float),
                                final_time=final_time * shooting.time_scale, nodes=nodes, iterations=0,
                                alpha=shooting.alpha)
    shooting.fill_trajectory(candidate)
    reason = solver.criteria.rejects(candidate)
    return reason is None, norm, reason or 'ok'


def _walk_step(model, rng: np.random.Generator, x: np.ndarray, eta: float) -> np.ndarray:
    """The walks' step from x (U(-η r, η r) per variable), redrawn while it leaves the area (then clipped)."""
    lower, upper = np.asarray(model.initial_area_lower), np.asarray(model.initial_area_upper)
    step = eta * (upper - lower)
    for _ in range(100):
        candidate = x + rng.uniform(-step, step)
        if model.in_initial_area(candidate):
            return candidate
    return np.clip(candidate, lower, upper)


def run(*, problem_name: str, steps: int, seed: int, xtol: float | None = None, epsfcn: float | None = None,
        verify_residual: float = 1e-6, baseline_limit_s: float = 300.0, eta: float = 0.02,
        echo: bool = True) -> dict:
    from lander_guidance.optimal.shooting import ShootingGuess
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    solver = IndirectSolver(problem=problem)
    shooting, model = solver.shooting, problem.model
    baseline = BaselineShooting(shooting)
    rng = np.random.default_rng(seed)
    lower, upper = problem.walk_start_area

    # the walk's start, cold, then one warm step untimed: every numba kernel is compiled before timing
    previous = None
    for _ in range(10):
        previous = solver.solve(initial_state=rng.uniform(lower, upper))
        if solver.criteria.rejects(previous) is None:
            break
    if solver.criteria.rejects(previous) is not None:
        raise RuntimeError(f'{problem_name}: no walk start solved ({previous.message})')
    warm_up = solver.solve(initial_state=_walk_step(model, rng, previous.initial_state, eta), previous=previous)
    if solver.criteria.rejects(warm_up) is None:
        previous = warm_up
    shooting.residual(shooting.pack(solver.warm_guess(previous, previous.initial_state)),
                      model.to_model_units(previous.initial_state))

    rows = []
    for index in range(steps):
        x_next = _walk_step(model, rng, previous.initial_state, eta)
        z0 = shooting.pack(solver.warm_guess(previous, x_next))

        started = time.perf_counter()
        ours = solver.solve(initial_state=x_next, previous=previous)
        ours_s = time.perf_counter() - started
        ours_reason = solver.criteria.rejects(ours)
        ours_ok = ours_reason is None
        ours_norm, z_ours = float('nan'), None
        if ours_ok:
            z_ours = shooting.pack(ShootingGuess(final_time=shooting.model_time(ours), nodes=ours.nodes))
            ours_norm = float(np.abs(shooting.residual(z_ours, model.to_model_units(x_next))).max())

        started = time.perf_counter()
        z_base, info = baseline.solve(z0, model.to_model_units(x_next), xtol=xtol, epsfcn=epsfcn,
                                      limit_s=baseline_limit_s)
        base_s = time.perf_counter() - started
        base_ok, base_norm, base_reason = _baseline_verdict(solver, x_next, z_base, verify_residual)
        # how far apart the two answers are (the same extremal: ~1e-9; a baseline that our residual
        # rejects although it is this close points at our residual, not at the baseline)
        distance = float(np.abs(z_base - z_ours).max()) if z_base is not None and z_ours is not None else float('nan')

        row = {'step': index, 'ours_s': ours_s, 'ours_path': solver.last_path, 'ours_verified': ours_ok,
               'ours_iterations': ours.iterations, 'ours_jacobians': ours.jacobian_evaluations,
               'ours_residual': ours_norm, 'ours_reason': ours_reason or 'ok',
               'baseline_s': base_s, 'baseline_verified': base_ok, 'baseline_residual': base_norm,
               'baseline_nfev': info['nfev'], 'baseline_success': info['success'],
               'baseline_reason': base_reason, 'baseline_message': info['message'],
               'max_abs_difference_of_unknowns': distance}
        rows.append(row)
        if echo:
            print(f"step {index}: ours {ours_s * 1e3:8.1f} ms ({row['ours_path']}, {ours.iterations} it, "
                  f"{ours.jacobian_evaluations} J, {'verified' if ours_ok else 'REJECTED: ' + row['ours_reason']}"
                  f", residual {ours_norm:.1e})   baseline {base_s:8.2f} s ({info['nfev']} evaluations, "
                  f"{'verified' if base_ok else 'NOT verified: ' + base_reason + ' [' + info['message'] + ']'}"
                  f", residual {base_norm:.1e}; |z_baseline - z_ours| {distance:.1e})", flush=True)
        if ours_ok:
            previous = ours  # as in a walk; after a rejected solve, the next step starts from the last good one

    ours_total = sum(r['ours_s'] for r in rows)
    base_total = sum(r['baseline_s'] for r in rows)
    ours_verified = sum(r['ours_verified'] for r in rows)
    base_verified = sum(r['baseline_verified'] for r in rows)
    ours_per = ours_total / ours_verified if ours_verified else math.inf
    base_per = base_total / base_verified if base_verified else math.inf
    ratio = base_per / ours_per if math.isfinite(ours_per) else float('nan')
    return {
        'problem': problem_name, 'steps': steps, 'seed': seed, 'segments': shooting.config.segments,
        'unknowns': int(z0.shape[0]), 'xtol': xtol, 'epsfcn': epsfcn, 'verify_residual': verify_residual,
        'ours_verified': ours_verified, 'baseline_verified': base_verified,
        'ours_mean_s_per_verified': ours_per, 'baseline_mean_s_per_verified': base_per,
        'ours_median_step_s': float(np.median([r['ours_s'] for r in rows])),
        'baseline_median_step_s': float(np.median([r['baseline_s'] for r in rows])),
        'ratio_per_verified': ratio,
        'baseline_stopped': sum(r['baseline_reason'] == 'stopped' for r in rows),
        'per_step': rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--steps', type=int, default=5)
    parser.add_argument('--seed', type=int, default=3)
    parser.add_argument('--xtol', type=float, default=None, help="root(method='hybr') xtol (default: scipy's, 1.49e-8)")
    parser.add_argument('--epsfcn', type=float, default=None,
                        help="hybr's finite-difference step parameter (default: MINPACK's, machine precision)")
    parser.add_argument('--verify-residual', type=float, default=1e-6)
    parser.add_argument('--baseline-limit-s', type=float, default=300.0)
    args = parser.parse_args()
    result = run(problem_name=args.problem, steps=args.steps, seed=args.seed, xtol=args.xtol,
                 epsfcn=args.epsfcn, verify_residual=args.verify_residual,
                 baseline_limit_s=args.baseline_limit_s)
    bound = ' (at least: baseline solves stopped at the time limit)' if result['baseline_stopped'] else ''
    print(f"{result['problem']}: verified ours {result['ours_verified']}/{result['steps']}, baseline "
          f"{result['baseline_verified']}/{result['steps']}; mean time per verified trajectory: ours "
          f"{result['ours_mean_s_per_verified'] * 1e3:.1f} ms, baseline {result['baseline_mean_s_per_verified']:.2f} s"
          f" -> {result['ratio_per_verified']:.0f} x{bound}")
    print(json.dumps({k: v for k, v in result.items() if k != 'per_step'}))


if __name__ == '__main__':
    main()
