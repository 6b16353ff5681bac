"""A navigation filter for a policy: the noisy navigation state smoothed by a Kalman filter on the nominal model,
before the policy is asked.

The navigation shows z_k = x(t_k − L) + n_k, n_k ~ N(0, diag σ²) (``lander_sim.dispersions``). The filter keeps an
estimate x̂ of the state shown (the one at t_k − L) and its covariance P, in the model's own units (x / scales),
and per call (one a control period T):

- predict, through the command that moved the vehicle between the two states shown: with the known latency plus
  delay L + D = n T (``delay_s``; 0 when the guidance compensates none), the command given n + 1 calls ago (before
  one has been given, the simulator's initial held control, the lower bound clipped to zero)::

      x̂⁻ = Φ(x̂, u),   F = ∂Φ/∂x (forward differences),   P⁻ = F P Fᵀ + Q,

  Φ the nominal model over T (``lander_sim.integrator``'s RK4, one step per period unless ``physics_dt_s``);
- correct with the measurement (all states measured, H = I)::

      S = P⁻ + R,   K = P⁻ S⁻¹,   x̂ = x̂⁻ + K (z − x̂⁻),   P = (I − K) P⁻ (I − K)ᵀ + K R Kᵀ,

  R = diag(σ²) from the set's ``navigation_sigma`` (what the navigation system knows of its sensor); a state with
  no σ (the mass: a gauging bias, no noise) is taken as shown (σ = ``EXACT_SIGMA`` of its model unit).

The process noise Q covers what the nominal model does not know, from the same set's 1σ values: per period, the
deviations of Φ under a thrust acceleration off by √(σ_T² + σ_m²) (throttle and mass), a steering control off by
σ_s |u2| + b, a gravity off by σ_g g and a mass flow off by σ_Isp. Those errors are constant over a landing, not
white: a constant deviation g per period adds up to N g over N periods, a white one of covariance c g gᵀ to
√(N c) g; they agree at N = c, so Q = N_c Σ g gᵀ with N_c = ``correlation_time_s`` × rate (the model errors
followed as white noise of the size they reach over that time; longer: a more cautious filter, closer to the raw
measurement). The first call takes the measurement as it is (P = R).

It keeps its estimate and the commands: one instance per landing.
"""
from __future__ import annotations

import collections
import math
from typing import Callable

import numpy as np

from lander_guidance.learning.prediction import delay_periods
from lander_sim.dispersions import MASS_STATE, STEERING_UNIT, DispersionSet
from lander_sim.integrator import Propagator, compiled_propagator
from lander_sim.models import LandingModel

CORRELATION_TIME_S = 1.0  # [s] N_c / rate: the horizon over which the constant model errors are matched
EXACT_SIGMA = 1e-9  # [model units] σ of a state the navigation shows without noise (taken as shown)
JACOBIAN_STEP = 1e-7  # [model units] forward-difference step of F


_STEPS: dict[str, object] = {}


def _kalman_step(propagate):
    """numba function (x, P, z, r (n,), controls (k, m), extra (e, n), c, dt, steps, h, m_index, isp_sigma) ->
    (x̂, P): the filter's step (module docstring) in model units on ``propagate`` (``integrator.compile_rk4``'s
    RK4). The rows of ``controls``: the command, then the command off by the thrust and steering σ; ``extra``:
    further deviation columns (the gravity's); c = N_c; r the diagonal of R. Plain loops (n ≤ 7), no LAPACK."""
    import numba

    @numba.njit
    def step(x, p, z, r, controls, extra, c, dt, steps, h, m_index, isp_sigma):
        n, k = x.shape[0], controls.shape[0]
        none = np.empty(0)
        predicted = propagate(x, controls[0], dt, steps, none)
        f = np.empty((n, n))
        for j in range(n):
            shifted = x.copy()
            shifted[j] += h
            column = propagate(shifted, controls[0], dt, steps, none)
            for i in range(n):
                f[i, j] = (column[i] - predicted[i]) / h
        g = np.zeros((k + extra.shape[0], n))  # the deviation columns, the last the mass flow's
        for i in range(1, k):
            deviated = propagate(x, controls[i], dt, steps, none)
            for a in range(n):
                g[i - 1, a] = deviated[a] - predicted[a]
        for i in range(extra.shape[0]):
            g[k - 1 + i] = extra[i]
        if m_index >= 0:
            g[k - 1 + extra.shape[0], m_index] = (predicted[m_index] - x[m_index]) * isp_sigma
        fp = np.zeros((n, n))  # F P
        for a in range(n):
            for b in range(n):
                for i in range(n):
                    fp[a, b] += f[a, i] * p[i, b]
        prior = np.zeros((n, n))  # P⁻ = F P Fᵀ + c Σ g gᵀ
        for a in range(n):
            for b in range(n):
                total = 0.0
                for i in range(n):
                    total += fp[a, i] * f[b, i]
                for i in range(g.shape[0]):
                    total += c * g[i, a] * g[i, b]
                prior[a, b] = total
        lower = np.zeros((n, n))  # S = P⁻ + R = L Lᵀ (Cholesky)
        for a in range(n):
            for b in range(a + 1):
                total = prior[a, b] + (r[a] if a == b else 0.0)
                for i in range(b):
                    total -= lower[a, i] * lower[b, i]
                lower[a, b] = np.sqrt(total) if a == b else total / lower[b, b]
        gain = np.empty((n, n))  # K = P⁻ S⁻¹: row a solves S kᵀ = (row a of P⁻)ᵀ
        y = np.empty(n)
        for a in range(n):
            for i in range(n):
                total = prior[a, i]
                for j in range(i):
                    total -= lower[i, j] * y[j]
                y[i] = total / lower[i, i]
            for i in range(n - 1, -1, -1):
                total = y[i]
                for j in range(i + 1, n):
                    total -= lower[j, i] * gain[a, j]
                gain[a, i] = total / lower[i, i]
        estimate = predicted.copy()
        for a in range(n):
            for i in range(n):
                estimate[a] += gain[a, i] * (z[i] - predicted[i])
        rest = -gain  # I − K
        for a in range(n):
            rest[a, a] += 1.0
        rp = np.zeros((n, n))
        for a in range(n):
            for b in range(n):
                for i in range(n):
                    rp[a, b] += rest[a, i] * prior[i, b]
        posterior = np.empty((n, n))  # (I − K) P⁻ (I − K)ᵀ + K R Kᵀ (Joseph form)
        for a in range(n):
            for b in range(n):
                total = 0.0
                for i in range(n):
                    total += rp[a, i] * rest[b, i] + gain[a, i] * r[i] * gain[b, i]
                posterior[a, b] = total
        return estimate, posterior

    return step


def _compiled_step(model: LandingModel):
    """``_kalman_step`` for ``model``, compiled once per process at its first instance (seconds: it is compiled
    there, before the first landing, not at the first call in flight); None without numba."""
    if model.name not in _STEPS:
        propagate = compiled_propagator(model)
        _STEPS[model.name] = None if propagate is None else _kalman_step(propagate)
        if _STEPS[model.name] is not None:
            n, m = model.n_state, model.n_control
            _STEPS[model.name](np.ones(n), np.eye(n), np.ones(n), np.ones(n), np.zeros((2, m)), np.zeros((1, n)),
                               1.0, 0.01, 1, 1e-7, -1, 0.0)
    return _STEPS[model.name]


def _python_step(model: LandingModel, propagator: Propagator):  # pragma: no cover - numba is in the requirements
    """``_kalman_step`` in numpy on ``propagator`` (SI), for a process without numba: the same equations."""
    scales = model.scales

    def step(x, p, z, r, controls, extra, c, dt, steps, h, m_index, isp_sigma):
        n = x.shape[0]
        phi = lambda x_, u_: propagator(x_ * scales, u_) / scales  # noqa: E731
        predicted = phi(x, controls[0])
        f = np.column_stack([(phi(x + h * np.eye(n)[j], controls[0]) - predicted) / h for j in range(n)])
        g = [phi(x, u) - predicted for u in controls[1:]] + list(extra)
        if m_index >= 0:
            flow = np.zeros(n)
            flow[m_index] = (predicted[m_index] - x[m_index]) * isp_sigma
            g.append(flow)
        g = np.array(g)
        prior = f @ p @ f.T + c * (g.T @ g)
        gain = np.linalg.solve(prior + np.diag(r), prior).T
        rest = np.eye(n) - gain
        return predicted + gain @ (z - predicted), rest @ prior @ rest.T + gain @ np.diag(r) @ gain.T

    return step


def check_filter_set(*, model: LandingModel, dispersions: DispersionSet) -> DispersionSet:
    """``dispersions`` itself; ValueError (``DispersionError``) for an entry that is not a state of ``model``, or a
    set without any navigation noise (nothing to filter)."""
    dispersions.checked_for(model)
    if not any(value > 0.0 for value in dispersions.navigation_sigma.values()):
        raise ValueError(f'a navigation filter needs a navigation_sigma > 0 for at least one state of {model.name}; '
                         f'the set {dispersions.name!r} has none')
    return dispersions


class NavigationFilterPolicy:
    """``policy`` asked at the filtered navigation state (module docstring): SI state (n,) -> control.

    :param policy: SI state -> control (the network, or the network with its margin and delay compensation).
    :param model: the nominal model the filter predicts with; its state names key the set's σ.
    :param dispersions: the 1σ set the filter is designed for: ``navigation_sigma`` [SI of each state] its
        measurement noise, the thrust, mass, steering, gravity and Isp σ its process noise.
    :param control_rate_hz: the rate [Hz] the policy is called at, one call per period.
    :param delay_s: the known state latency plus control delay [s], whole periods (0: the command given at the
        last call is taken to have moved the vehicle between the two states shown).
    :param correlation_time_s: [s] > 0, the horizon over which the constant model errors are matched as white
        process noise (module docstring).
    :param physics_dt_s: the largest RK4 step [s] of the prediction (None: one step per control period; over 10 ms
        its truncation error is many orders below the navigation noise, and the filter's step costs a tenth).
    :raises ValueError: a set that does not fit the model or has no navigation noise, a bad rate, delay or
        correlation time.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel,
                 dispersions: DispersionSet, control_rate_hz: float, delay_s: float = 0.0,
                 correlation_time_s: float = CORRELATION_TIME_S, physics_dt_s: float | None = None) -> None:
        check_filter_set(model=model, dispersions=dispersions)
        if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz) and control_rate_hz > 0):
            raise ValueError(f'control rate must be a finite number of Hz > 0, got {control_rate_hz!r}')
        if not (isinstance(correlation_time_s, (int, float)) and not isinstance(correlation_time_s, bool)
                and math.isfinite(correlation_time_s) and correlation_time_s > 0.0):
            raise ValueError(f'correlation time must be a finite number of seconds > 0, got {correlation_time_s!r}')
        self.policy = policy
        self.model = model
        self.dispersions = dispersions
        self.periods = delay_periods(delay_s=delay_s, control_rate_hz=control_rate_hz)
        period = 1.0 / control_rate_hz
        nominal = Propagator(model=model, duration=period, physics_dt=physics_dt_s or period)
        self._step = _compiled_step(model) or _python_step(model, nominal)
        self._steps, self._dt_model = nominal.steps, nominal._dt_model
        self._scales = model.scales
        self._lower = np.asarray(model.control_lower, dtype=float)
        self._upper = np.asarray(model.control_upper, dtype=float)
        n = model.n_state
        sigma_si = np.array([dispersions.navigation_sigma.get(name, 0.0) for name in model.state_names])
        sigma = np.where(sigma_si > 0.0, sigma_si / self._scales, EXACT_SIGMA)
        self._r = sigma ** 2  # the diagonal of R
        self._correlation_periods = correlation_time_s * control_rate_hz
        d = dispersions
        self._thrust_sigma = math.hypot(d.thrust_scale_sigma, d.mass_sigma)
        self._steering_scale_sigma = d.steering_scale_sigma
        self._steering_bias = d.steering_bias_sigma / STEERING_UNIT[model.name]  # control units of u2
        self._isp_sigma = d.isp_sigma if MASS_STATE in model.state_names else 0.0
        self._m_index = model.state_names.index(MASS_STATE) if MASS_STATE in model.state_names else -1
        # the gravity error: a vertical acceleration σ_g g, over one period on (z, v_z), model units
        gravity = float(model.parameters['gravity_m_s2']) * d.gravity_sigma
        self._gravity_column = np.zeros(n)
        self._gravity_column[model.velocity_indices[-1]] = gravity * period / self._scales[model.velocity_indices[-1]]
        self._gravity_column[model.altitude_index] = 0.5 * gravity * period ** 2 / self._scales[model.altitude_index]
        self._extra = self._gravity_column[None, :]
        initial = model.clip_control(np.zeros(model.n_control))
        self._commands = collections.deque([initial] * (self.periods + 1), maxlen=self.periods + 1)
        self.estimate: np.ndarray | None = None  # x̂, model units
        self.covariance: np.ndarray | None = None  # P, model units

    def _controls(self, u: np.ndarray) -> np.ndarray:
        """u, then u with the thrust off by σ (when thrusting) and with the steering off by σ_s |u2| + b."""
        controls = [u]
        if self._thrust_sigma and u[0] != 0.0:
            thrust = u.copy()
            thrust[0] = u[0] * (1.0 + self._thrust_sigma)
            controls.append(thrust)
        steering = self._steering_scale_sigma * abs(u[1]) + self._steering_bias
        if steering:
            turned = u.copy()
            turned[1] = u[1] + steering
            controls.append(turned)
        return np.array(controls)

    def filtered(self, state: np.ndarray) -> np.ndarray:
        """The estimate after the measurement ``state`` (SI, the navigation's), SI."""
        z = np.asarray(state, dtype=float) / self._scales
        if self.estimate is None or not (np.isfinite(self.estimate).all() and np.isfinite(self._commands[0]).all()):
            self.estimate, self.covariance = z.copy(), np.diag(self._r)
            return z * self._scales
        self.estimate, self.covariance = self._step(
            self.estimate, self.covariance, z, self._r, self._controls(self._commands[0]), self._extra,
            self._correlation_periods, self._dt_model, self._steps, JACOBIAN_STEP, self._m_index, self._isp_sigma)
        return self.estimate * self._scales

    def __call__(self, state: np.ndarray) -> np.ndarray:
        u = self.policy(self.filtered(state))
        self._commands.append(np.clip(np.asarray(u, dtype=float), self._lower, self._upper))
        return u
