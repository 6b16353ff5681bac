"""Direct transcription of a landing problem (free final time) solved with IPOPT through CasADi.

The dynamics and the running cost come from the model's own scalar functions: ``model.dynamics`` is
re-bound to a ``math`` namespace whose functions are CasADi's, so the same source yields the SX graph
(one formula for f). The NLP is built once per (model, intervals, method) and cached; the initial
state and α are NLP parameters, so repeated solves only change numbers.

Transcription on the scaled time τ ∈ [0, 1], t = τ t_f, K intervals of real length h = t_f / K:

- ``trapezoidal``: d_k = x_{k+1} - x_k - h/2 (f_k + f_{k+1}),  J = Σ h/2 (L_k + L_{k+1}).
- ``hermite-simpson`` (separated form, midpoint state and control are variables):
  c_k = x_m - (x_k + x_{k+1})/2 - h/8 (f_k - f_{k+1}),
  d_k = x_{k+1} - x_k - h/6 (f_k + 4 f_m + f_{k+1}),  J = Σ h/6 (L_k + 4 L_m + L_{k+1}).

Costates (H = L + λ·f, λ̇ = -∂H/∂x). With the NLP Lagrangian J + Σ μ_k·d_k + Σ ν_k·c_k (IPOPT's
sign), stationarity in the controls gives:

- at a Hermite-Simpson midpoint: (2h/3)(L_u + (-μ_k)·f_u) = 0, so λ(t_m) = -μ_k exactly;
  in x_m: ν_k = (2h/3) λ̇(t_m), a small O(h) multiplier;
- at node k, with quadrature weight w_k (h/6 at the ends, h/3 inside; h/2 resp. h for trapezoidal):
  λ_k = -[h/6 (μ_{k-1} + μ_k) + h/8 (ν_k - ν_{k-1})] / w_k   (Hermite-Simpson, μ_{-1} = μ_K = 0, same ν),
  λ_k = -[h/2 (μ_{k-1} + μ_k)] / w_k                        (trapezoidal; λ(t_m) ≈ -μ_k).
  Inside, that is -(μ_{k-1} + μ_k)/2 - (3/8)(ν_k - ν_{k-1}) ≈ λ(t_k) + O(h²). These node costates satisfy
  the discrete control stationarity, so u*(x_k, λ_k) from ``model.optimal_control`` gives the direct
  controls at the interior nodes (bounds included: the bound multipliers have the sign of the clip).
- End nodes: the one-sided formula above is poor there for λ_θ, which moves fast near t_f. Instead
  λ(0) = -η from the multiplier η of x_0 = x0 (the sensitivity ∂J*/∂x0 = -η, checked against finite
  differences of J* in the tests) and λ(t_f) = ζ from the multiplier ζ of x_K = target (stationarity in
  x_K: ζ = -μ_{K-1} + ν_{K-1}/2 + (h/6) μ_{K-1}·f_x + … = λ(t_f) + O(h²)).
"""
from __future__ import annotations

import math
import time
import types
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from lander_sim.problems import Problem

METHODS = ('hermite-simpson', 'trapezoidal')


@dataclass(kw_only=True)
class DirectSolution:
    """A direct solution. Controls and costates live on the K+1 nodes. ``times``, ``final_time`` [s],
    ``states`` and ``cost`` (= ∫L dt, t in s) are SI; costates are in model units (the NLP is solved in
    the model's units, ``LandingModel``), as the indirect solver's are.

    ``costates`` are λ(t_k) in the convention H = L + λ·f, λ̇ = -∂H/∂x (λ(0) = ∂J*/∂x0). For
    Hermite-Simpson the ``midpoint_*`` arrays (K, ·) hold the interval midpoints (λ there is -μ_k);
    for trapezoidal they are None. ``cost`` is the NLP objective (the quadrature of L), ``message``
    IPOPT's return status.
    """

    success: bool
    final_time: float
    cost: float
    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    costates: np.ndarray
    iterations: int
    solve_time_s: float
    message: str
    method: str
    intervals: int
    midpoint_times: np.ndarray | None = None
    midpoint_states: np.ndarray | None = None
    midpoint_controls: np.ndarray | None = None
    midpoint_costates: np.ndarray | None = None
    _primal: np.ndarray | None = field(default=None, repr=False)


class _CasadiMath:
    """Stand-in for ``math`` whose functions take CasADi symbols (constants are math's)."""

    def __getattr__(self, name: str):
        value = getattr(math, name)
        if callable(value):
            replacement = {'fabs': ca.fabs, 'hypot': lambda a, b: ca.sqrt(a * a + b * b)}.get(name)
            if replacement is None:
                replacement = getattr(ca, name, None)
            if replacement is None:
                raise AttributeError(f'math.{name} has no CasADi counterpart')
            return replacement
        return value


def casadi_twin(function: Callable) -> Callable:
    """The same Python function with its global ``math`` replaced by CasADi's functions."""
    source = getattr(function, 'py_func', function)
    namespace = dict(source.__globals__)
    namespace['math'] = _CasadiMath()
    return types.FunctionType(source.__code__, namespace, source.__name__, source.__defaults__,
                              source.__closure__)


def casadi_dynamics(model) -> ca.Function:
    """f(x, u) of ``model`` as a CasADi SX function built from ``model.dynamics``."""
    x = ca.SX.sym('x', model.n_state)
    u = ca.SX.sym('u', model.n_control)
    out = [None] * model.n_state
    casadi_twin(model.dynamics)([x[i] for i in range(model.n_state)],
                                [u[i] for i in range(model.n_control)], out)
    return ca.Function('f', [x, u], [ca.vertcat(*out)], ['x', 'u'], ['xdot'])


def casadi_running_cost(model) -> ca.Function:
    """L(u, α) of ``model`` as a CasADi SX function built from ``model.running_cost``."""
    u = ca.SX.sym('u', model.n_control)
    alpha = ca.SX.sym('alpha')
    value = casadi_twin(model.running_cost)([u[i] for i in range(model.n_control)], alpha)
    return ca.Function('L', [u, alpha], [value], ['u', 'alpha'], ['L'])


@dataclass
class _Transcription:
    solver: ca.Function
    n_state: int
    n_control: int
    intervals: int
    method: str
    n_w: int
    lbw: np.ndarray
    ubw: np.ndarray
    n_g: int
    # index arrays into w / g
    ix: np.ndarray          # (K+1, n)
    iu: np.ndarray          # (K+1, m)
    ixm: np.ndarray | None  # (K, n)
    ium: np.ndarray | None  # (K, m)
    it: int
    g_init: np.ndarray      # (n,)
    g_defect: np.ndarray    # (K, n)
    g_mid: np.ndarray | None  # (K, n)
    g_final: np.ndarray     # (n_fixed,)
    fixed: np.ndarray       # indices of the states fixed at t_f
    time_scale: float       # s per model time unit
    scales: np.ndarray      # SI per model unit, per state


_CACHE: dict[tuple, _Transcription] = {}

_IPOPT_OPTIONS = {
    'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
    'ipopt.tol': 1e-10, 'ipopt.constr_viol_tol': 1e-10, 'ipopt.acceptable_tol': 1e-7,
    'ipopt.acceptable_constr_viol_tol': 1e-9,
}


def _build(problem: Problem, intervals: int, method: str, max_iterations: int) -> _Transcription:
    model = problem.model
    n, m, K = model.n_state, model.n_control, intervals
    f = casadi_dynamics(model)
    running = casadi_running_cost(model)
    hs = method == 'hermite-simpson'

    X = ca.SX.sym('X', n, K + 1)
    U = ca.SX.sym('U', m, K + 1)
    Xm = ca.SX.sym('Xm', n, K) if hs else None
    Um = ca.SX.sym('Um', m, K) if hs else None
    T = ca.SX.sym('T')
    x0 = ca.SX.sym('x0', n)
    alpha = ca.SX.sym('alpha')
    h = T / K

    parts = [ca.vec(X), ca.vec(U)] + ([ca.vec(Xm), ca.vec(Um)] if hs else []) + [T]
    w = ca.vertcat(*parts)
    offset = 0
    ix = np.arange(n * (K + 1)).reshape(K + 1, n); offset += n * (K + 1)
    iu = offset + np.arange(m * (K + 1)).reshape(K + 1, m); offset += m * (K + 1)
    ixm = ium = None
    if hs:
        ixm = offset + np.arange(n * K).reshape(K, n); offset += n * K
        ium = offset + np.arange(m * K).reshape(K, m); offset += m * K
    it = offset

    F = f.map(K + 1)(X, U)
    Lk = running.map(K + 1)(U, alpha)
    g_blocks = [X[:, 0] - x0]
    if hs:
        Fm = f.map(K)(Xm, Um)
        Lm = running.map(K)(Um, alpha)
        defects = X[:, 1:] - X[:, :-1] - h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:])
        mids = Xm - (X[:, :-1] + X[:, 1:]) / 2 - h / 8 * (F[:, :-1] - F[:, 1:])
        J = h / 6 * (ca.sum2(Lk[:, :-1] + Lk[:, 1:]) + 4 * ca.sum2(Lm))
        g_blocks += [ca.vec(defects), ca.vec(mids)]
    else:
        defects = X[:, 1:] - X[:, :-1] - h / 2 * (F[:, :-1] + F[:, 1:])
        J = h / 2 * ca.sum2(Lk[:, :-1] + Lk[:, 1:])
        g_blocks += [ca.vec(defects)]
    fixed = list(model.fixed_final_indices)
    g_blocks.append(X[fixed, K] - ca.DM(model.fixed_target_model_units))
    g = ca.vertcat(*g_blocks)
    g_init = np.arange(n)
    g_defect = n + np.arange(n * K).reshape(K, n)
    g_mid = (n + n * K + np.arange(n * K).reshape(K, n)) if hs else None
    g_final = g.shape[0] - len(fixed) + np.arange(len(fixed))

    lbw = np.full(w.shape[0], -np.inf)
    ubw = np.full(w.shape[0], np.inf)
    for idx in [iu] + ([ium] if hs else []):
        lbw[idx] = np.asarray(model.control_lower)
        ubw[idx] = np.asarray(model.control_upper)
    lbw[it], ubw[it] = 0.05 / model.time_scale_s, 1000.0 / model.time_scale_s

    nlp = {'x': w, 'p': ca.vertcat(x0, alpha), 'f': J, 'g': g}
    options = dict(_IPOPT_OPTIONS)
    options['ipopt.max_iter'] = max_iterations
    solver = ca.nlpsol(f'direct_{model.name}_{method.replace("-", "_")}_{K}', 'ipopt', nlp, options)
    return _Transcription(solver=solver, n_state=n, n_control=m, intervals=K, method=method,
                          n_w=w.shape[0], lbw=lbw, ubw=ubw, n_g=g.shape[0], ix=ix, iu=iu, ixm=ixm,
                          ium=ium, it=it, g_init=g_init, g_defect=g_defect, g_mid=g_mid,
                          g_final=g_final, fixed=np.array(fixed, dtype=int), time_scale=model.time_scale_s,
                          scales=model.scales)


def _transcription(problem: Problem, intervals: int, method: str, max_iterations: int) -> _Transcription:
    key = (problem.model.name, intervals, method, max_iterations)
    if key not in _CACHE:
        _CACHE[key] = _build(problem, intervals, method, max_iterations)
    return _CACHE[key]


def default_final_time(*, problem: Problem, initial_state: np.ndarray) -> float:
    """A rough t_f [s] = 0.6 + 0.6 sqrt(z0 + |x0|) (z0 altitude, x0 lateral offset [m]; fitted on QUAD-QC)."""
    model = problem.model
    x0 = np.asarray(initial_state, dtype=float)
    altitude = max(float(x0[model.altitude_index] - model.target[model.altitude_index]), 0.0)
    lateral = float(np.linalg.norm([x0[i] - model.target[i] for i in model.position_indices
                                    if i != model.altitude_index]))
    return 0.6 + 0.6 * math.sqrt(altitude + lateral)


def _cold_guess(tr: _Transcription, problem: Problem, x0: np.ndarray, tf: float) -> np.ndarray:
    """Straight line from x0 to the target (free final states held), constant control; model units."""
    model = problem.model
    K = tr.intervals
    w = np.zeros(tr.n_w)
    target = np.where(np.isnan(model.target), x0, np.asarray(model.target, dtype=float) / model.scales)
    s = np.linspace(0.0, 1.0, K + 1)[:, None]
    w[tr.ix] = x0 + s * (target - x0)
    guess = np.zeros(tr.n_control) if model.control_guess is None else np.asarray(model.control_guess)
    hover = np.clip(guess, model.control_lower, model.control_upper)
    w[tr.iu] = hover
    if tr.ixm is not None:
        sm = (s[:-1] + s[1:]) / 2
        w[tr.ixm] = x0 + sm * (target - x0)
        w[tr.ium] = hover
    w[tr.it] = tf / model.time_scale_s
    return w


def _trajectory_guess(tr: _Transcription, problem: Problem, trajectory: tuple) -> np.ndarray:
    """The collocation unknowns interpolated from samples (times [s], states SI, controls) and t_f [s]."""
    times, states, controls, final_time = trajectory
    model = problem.model
    K = tr.intervals
    w = np.zeros(tr.n_w)
    states = model.to_model_units(np.asarray(states, dtype=float))
    controls = np.clip(np.asarray(controls, dtype=float), model.control_lower, model.control_upper)

    def at(grid, values):
        return np.column_stack([np.interp(grid, times, values[:, j]) for j in range(values.shape[1])])

    nodes = np.linspace(0.0, final_time, K + 1)
    w[tr.ix], w[tr.iu] = at(nodes, states), at(nodes, controls)
    if tr.ixm is not None:
        mids = (nodes[:-1] + nodes[1:]) / 2
        w[tr.ixm], w[tr.ium] = at(mids, states), at(mids, controls)
    w[tr.it] = final_time / model.time_scale_s
    return w


def solve_direct(*, problem: Problem, initial_state: np.ndarray, intervals: int = 60,
                 method: str = 'hermite-simpson', final_time_guess: float | None = None,
                 warm_start: DirectSolution | None = None, max_iterations: int = 500,
                 alpha: float | None = None, trajectory_guess: tuple | None = None) -> DirectSolution:
    """Minimise ∫L dt from ``initial_state`` (SI) to the model's target, free final time, at ``alpha``
    (default: the problem's).

    ``warm_start`` (a solution with the same intervals and method, e.g. of a nearby initial state) or
    ``trajectory_guess`` ((times [s], states SI, controls, t_f [s]) samples of a trajectory, e.g. an
    indirect solution) replaces the cold guess: straight-line states, hover thrust, t_f from
    ``final_time_guess`` [s] or ``default_final_time``. The NLP is built on the first call per (model,
    intervals, method).
    """
    if method not in METHODS:
        raise ValueError(f'unknown method {method!r}; known: {", ".join(METHODS)}')
    if intervals < 2:
        raise ValueError('intervals must be >= 2')
    model = problem.model
    x_si = np.asarray(initial_state, dtype=float).reshape(model.n_state)
    x0 = model.to_model_units(x_si)
    tr = _transcription(problem, intervals, method, max_iterations)
    p = np.concatenate([x0, [problem.alpha if alpha is None else float(alpha)]])
    args = dict(p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=0.0, ubg=0.0)
    if warm_start is not None and warm_start._primal is not None \
            and warm_start._primal.shape[0] == tr.n_w and warm_start.method == method:
        args['x0'] = warm_start._primal
    elif trajectory_guess is not None:
        args['x0'] = _trajectory_guess(tr, problem, trajectory_guess)
    else:
        tf = final_time_guess if final_time_guess is not None else default_final_time(
            problem=problem, initial_state=x_si)
        args['x0'] = _cold_guess(tr, problem, x0, float(tf))
    start = time.perf_counter()
    result = tr.solver(**args)
    elapsed = time.perf_counter() - start
    stats = tr.solver.stats()
    return _unpack(tr, result, stats, elapsed)


def solve_direct_tries(*, final_time_guesses: tuple[float | None, ...], **arguments) -> DirectSolution:
    """``solve_direct`` from each first guess of t_f [s] in turn (None: the default guess), until one
    succeeds; the last result otherwise. IPOPT may call the problem infeasible from a straight-line
    guess that is too short, e.g. for a lander that climbs at the start."""
    result = None
    for guess in final_time_guesses:
        result = solve_direct(final_time_guess=guess, **arguments)
        if result.success:
            break
    return result


def _unpack(tr: _Transcription, result: dict, stats: dict, elapsed: float) -> DirectSolution:
    K = tr.intervals
    w = np.asarray(result['x']).ravel()
    lam = np.asarray(result['lam_g']).ravel()
    tf = float(w[tr.it])
    h = tf / K
    times = np.linspace(0.0, tf, K + 1) * tr.time_scale
    states = w[tr.ix] * tr.scales
    controls = w[tr.iu]
    mu = lam[tr.g_defect]
    zeros = np.zeros((1, tr.n_state))
    mu_left = np.vstack([zeros, mu])    # μ_{k-1}, k = 0..K
    mu_right = np.vstack([mu, zeros])   # μ_k
    if tr.method == 'hermite-simpson':
        nu = lam[tr.g_mid]
        nu_left = np.vstack([zeros, nu])
        nu_right = np.vstack([nu, zeros])
        weights = np.full(K + 1, h / 3)
        weights[[0, K]] = h / 6
        costates = -(h / 6 * (mu_left + mu_right) + h / 8 * (nu_right - nu_left)) / weights[:, None]
        mid = dict(midpoint_times=(times[:-1] + times[1:]) / 2, midpoint_states=w[tr.ixm] * tr.scales,
                   midpoint_controls=w[tr.ium], midpoint_costates=-mu)
    else:
        weights = np.full(K + 1, h)
        weights[[0, K]] = h / 2
        costates = -(h / 2 * (mu_left + mu_right)) / weights[:, None]
        mid = {}
    costates[0] = -lam[tr.g_init]
    costates[K] = 0.0  # transversality for the free final states
    costates[K, tr.fixed] = lam[tr.g_final]
    status = stats.get('return_status', '')
    success = bool(stats.get('success', False)) or status == 'Solved_To_Acceptable_Level'
    return DirectSolution(
        success=success, final_time=tf * tr.time_scale, cost=float(result['f']) * tr.time_scale,
        times=times, states=states,
        controls=controls, costates=costates,
        iterations=int(stats.get('iter_count', -1)), solve_time_s=elapsed, message=status,
        method=tr.method, intervals=K, _primal=w, **mid)
