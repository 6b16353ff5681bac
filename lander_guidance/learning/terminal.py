"""A terminal regulator for a policy: near the target the network hands over to a linear-quadratic regulator about
hover at the target.

Why. A network that imitates optimal landings has few examples in the last tolerance units before the target (its
trajectories end there), and some landings linger there: TVR's attitude tolerances are 0.02° and 0.004°/s, and a
network that brings the vehicle within two tolerance units can take a minute more to null θ and ω. Close to the
target the dynamics are nearly linear, and the classical answer is a local linear feedback in a terminal set
(dual-mode control).

The regulator. The regulated states are those with a fixed final value (``LandingModel.fixed_final_indices``; the
mass, free at t_f, is a parameter read from the state shown). At the shown mass m:

- the hover control u_h solves f(x*, u_h) = 0 on the regulated states within the control box (x* the target);
- A = ∂f/∂x, B = ∂f/∂u there (central differences, SI), discretised for the control period T with a zero-order
  hold: [A_d B_d] from exp([[A, B], [0, 0]] T);
- weights by Bryson's rule: Q = diag(1/τ_i²), τ_i the success tolerance of the state's group (m, m/s, rad, rad/s),
  so that one tolerance unit on any state weighs alike; R = diag(1/Δu_j²), Δu_j the room of control j: the
  distance from u_h to the nearer bound, or less where the linear model stops holding before it (the largest Δu
  with |f(x*, u_h ± Δu e_j) − f(x*, u_h) ∓ B Δu e_j| ≤ 10 % of |B Δu e_j|: SSC's thrust angle 0.20 rad, where the
  vertical thrust lost to its cosine reaches a tenth of the lateral thrust gained);
- K = (R + B_dᵀ P B_d)⁻¹ B_dᵀ P A_d from the discrete algebraic Riccati equation; u = u_h + clip(−K (x − x*), ±Δu),
  within the control box.

The gain depends on the mass (the hover thrust, the thrust acceleration per unit of control); it is computed once
per mass bucket (``MASS_BUCKET`` relative) and kept.

The handover, state by state (no memory: a guidance node needs no reset between landings): with d the distance to
the target in tolerance units (``Problem.tolerance_units_distance``) and the outer radius d_o (``radius_tu``),
u = w u_LQR + (1 − w) u_network, w = clip(2 (d_o − d) / d_o, 0, 1): the network alone outside d_o, the regulator
alone inside d_o / 2, a linear blend between, so the command is continuous in the state.

The hold (``hold``, off by default). The stateless handover lets go of a state that leaves its radius, and on a
mass-optimal lander the regulator's own climb can take it there: TVR-MOC's final burn on an engine 1.5 % weaker than
believed stops 13-33 m below the target, the regulator climbs back faster than the 0.7 m/s tolerance, the blend hands
the network its share back and the network, below the target and climbing (nothing like its training), climbs away
at full thrust (docs/robustness.md). With the hold, the regulator's share never decreases over a landing,
w_k = max(w_{k-1}, w(x_k)): the share reached is kept. It keeps state, so it is one instance per landing
(``make_policy`` builds a fresh one; ``reset``); with the hold off the handover is the stateless one, bit for bit.

The reach (``reach_horizon_s``, off by default). A fixed radius in tolerance units is a poor picture of where the
regulator can land a state: TVR's attitude tolerances (0.02°, 0.004°/s) put a lander at the target, nearly stopped,
with ω = 0.04°/s ten units away, and one 1 m above it rising at 2.5 m/s ten units away too, though the regulator's
bounded control brings either in within seconds; the network, which has never seen a lander rising or spinning at
the target (its trajectories end there), answers with 57-100 % thrust and climbs hundreds of metres before it comes
back (docs/robustness.md). With the reach on, each state shown that is receding and not yet handed over is tested.
Receding: moving away from the target point ((r − r*)·(v − v*) > 0, over the position and velocity groups) and
farther from it in tolerance units than the state shown before: past a closest approach that did not enter. (The
distance alone is not enough: on a normal approach it can grow with the attitude terms while the vehicle still
closes in; r·v alone flips with the noise near a hover; either fired on approaches of dispersed landings, which the
slower regulator then flew, docs/robustness.md.) The test: the regulator is flown from the state on the model's
dynamics (its command, with its gain at the mass shown, held over each control period; one RK4 step per period)
for at most ``reach_horizon_s``; if that flight enters the success region (every group within its tolerance)
without going below the problem's floor, the state is in the regulator's reach, and the regulator takes it for the
rest of the landing (its share 1 from then on: the policy keeps state, one per landing, or ``reset``). The terminal
set so defined is the set of states from which the saturated regulator itself lands within the horizon, on the
nominal model: where it is valid, rather than a ball. A state below the target's altitude and climbing (v_z > 0)
is tested too: no optimal landing passes through one (each descends onto the target),
and a mass-optimal lander whose final burn stops below the target is one (SSC-MOC from A2: it stops 13-23 m below,
the network holds full thrust and passes the target at 15 m/s, too fast for the regulator to catch as it recedes;
RESULTS.md). Only these states are tested, so a landing that
approaches normally stays the network's (which flies it near the optimum) until the radius. With the reach off the
handover is the one above, bit for bit.

The attitude pace (``TerminalRegulator(attitude_pace_s=)``; the reach's, ``reach_pace_s``; off by default). Bryson's
weights make the regulator slow on TVR's attitude: with θ and ω both weighed per tolerance unit, a deviation of one
unit in θ is worth nulling only at the rate one unit of ω carries, τ_θ/τ_ω = 0.02°/(0.004°/s) = 5 s, and the
attitude mode decays with that time constant: a lander the reach takes over with θ ten units off enters about 12 s
later, hovering (5-20 % of a landing's cost; docs/robustness.md). With the pace t_p > 0 the angular rate's weight in
Q is 1/max(τ_ω, τ_θ/t_p)²: one unit of θ is worth nulling within t_p; the other weights, R, the room and the hover
control are Bryson's as above. (Cheaper control does not help: the slow modes come from Q's ratios, not from R; a
prescribed decay rate for every mode makes the saturated lateral loop diverge; relaxing the velocity weight too
gained nothing on the traced states.) With the pace 0 the regulator is the one above, bit for bit. It needs an
angular-rate tolerance (TVR). The handover flies it for the reach alone (its tests and the landings it takes): near
the box the relaxed ω weight is slower on ω itself, which the entry needs within 0.004°/s, and the paced regulator
in the radius's blend cost 160 of 200 normal landings a little (median +0.12 points of cost, up to +2.8; seed 0,
docs/robustness.md), so the blend keeps Bryson's.

The decay rate (``decay_rate_per_s`` α, off by default). Bryson's weights make the regulator slow where it matters
for a time-optimal cost: on the QUAD a position tolerance of 0.1 m against a speed tolerance of 0.1 m/s leaves a
closed-loop mode at about 1/s whatever Q is scaled by against R (the clip at Δu takes the rest), and the regulator
needs 1-2 s to land a QUAD-TOC landing that the network has flown past the target. With α > 0 the gain is designed
for a prescribed degree of stability: the Riccati design on (A_d, B_d)/ρ, ρ = exp(−α T), puts every eigenvalue of
A_d − B_d K within ρ (every linear mode decays at least as fast as e^(−α t)). Too large an α is not faster in
the large: the gains grow, the clip saturates and the nonlinear closed loop can fall away (QUAD-TOC at α = 5/s:
11 of 200 landings crashed, RESULTS-ready figures in docs/terminal_toc.md). With α = 0 the design is the one
above, bit for bit.

The stall (``stall_s``, off by default). A landing that the network brings in stays the network's: the regulator
takes over, for good, only the first state within ``stall_radius_tu`` of the target (outside the success region)
whose closest approach within that radius has not improved (by at least ``STALL_PROGRESS`` of itself) over
``stall_s`` of control periods spent within it: a landing that hovers short of the target or has flown past it. Unlike the reach it needs no
rollout, and takes a hover as well (a hover does not recede). It keeps state, one per landing (``reset``).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.optimize

from lander_guidance.learning.policy import check_one_state
from lander_sim.problems import Problem

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a core dependency
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda function: function)

MASS_BUCKET = 0.01  # relative width of the mass buckets over which one gain is kept
LINEAR_TOLERANCE = 0.1  # relative error of B Δu against the true change of f that bounds the linear room Δu
STALL_PROGRESS = 0.01  # relative decrease of the closest approach that counts as closing in (the stall)
DIFFERENCE_STEP = 1e-6  # relative step of the central differences (of the state's model unit, of a control's range)


_ROLLOUTS: dict = {}


def _compiled_rollout(model):
    """numba function: the first control period at which the regulator flown on ``model``'s dynamics enters the
    success region (``TerminalRegulator.reach_time``), −1 if it does not or goes below the floor first; one per
    model, compiled on first use."""
    if model.name in _ROLLOUTS:
        return _ROLLOUTS[model.name]
    dynamics = njit(model.dynamics)

    @njit
    def first_entry(x0, scales, dt_model, regulated, target, k, u_hover, low, high, lower, upper, group_of,
                    tolerances, altitude, floor, steps):
        n, m, r, g = x0.size, u_hover.size, regulated.size, tolerances.size
        x = x0 / scales  # model units
        u = np.empty(m)
        squares = np.empty(g)
        k1, k2, k3, k4, y = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        for step in range(steps + 1):
            squares[:] = 0.0
            for i in range(r):
                e = x[regulated[i]] * scales[regulated[i]] - target[i]
                squares[group_of[i]] += e * e
            inside = True
            for j in range(g):
                if squares[j] > tolerances[j] * tolerances[j]:
                    inside = False
                    break
            if inside:
                return step
            if altitude >= 0 and x[altitude] * scales[altitude] < floor:
                return -1
            if step == steps:
                break
            for j in range(m):
                command = 0.0
                for i in range(r):
                    command -= k[j, i] * (x[regulated[i]] * scales[regulated[i]] - target[i])
                u[j] = min(max(u_hover[j] + min(max(command, low[j]), high[j]), lower[j]), upper[j])
            dynamics(x, u, k1)
            for i in range(n):
                y[i] = x[i] + 0.5 * dt_model * k1[i]
            dynamics(y, u, k2)
            for i in range(n):
                y[i] = x[i] + 0.5 * dt_model * k2[i]
            dynamics(y, u, k3)
            for i in range(n):
                y[i] = x[i] + dt_model * k3[i]
            dynamics(y, u, k4)
            for i in range(n):
                x[i] += dt_model / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        return -1

    _ROLLOUTS[model.name] = first_entry
    return first_entry


def state_tolerances(problem: Problem) -> np.ndarray:
    """The success tolerance of each state's group (n_state,) [SI]; NaN for states in no group (the mass)."""
    tolerances = np.full(problem.model.n_state, np.nan)
    for group, tolerance in zip(problem.distance_groups, problem.tolerance_vector):
        tolerances[list(group)] = tolerance
    return tolerances


class TerminalRegulator:
    """Linear-quadratic regulator about hover at the target (module docstring): SI state (n,) -> control (m,).

    :param problem: the landing problem (its model, target and success tolerances).
    :param control_rate_hz: [Hz] > 0, the rate at which the control is held (zero-order hold).
    :param attitude_pace_s: [s] > 0: the angular rate weighed so that one tolerance unit of attitude is worth nulling
        in this time (module docstring, "The attitude pace"); 0: Bryson's weights.
    :param decay_rate_per_s: [1/s] α ≥ 0: the gain designed for a prescribed degree of stability (module
        docstring, "The decay rate"): every closed-loop eigenvalue of the discretised linearisation within
        exp(−α T) in modulus; 0: the plain design, bit for bit.
    :raises ValueError: a rate that is not positive and finite, a decay rate or a pace that is negative or not
        finite, a pace given to a problem without an angular-rate tolerance; a model whose target cannot be held
        (no hover control within the box) or whose linearisation there is not stabilisable.
    """

    def __init__(self, *, problem: Problem, control_rate_hz: float, decay_rate_per_s: float = 0.0,
                 attitude_pace_s: float = 0.0) -> None:
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0.0):
            raise ValueError(f'the control rate must be positive and finite, not {control_rate_hz!r} Hz')
        if not (math.isfinite(decay_rate_per_s) and decay_rate_per_s >= 0.0):
            raise ValueError(f'the decay rate must be a non-negative number per second, not {decay_rate_per_s!r}')
        if not (math.isfinite(attitude_pace_s) and attitude_pace_s >= 0.0):
            raise ValueError(f'the attitude pace must be a non-negative number of seconds, not {attitude_pace_s!r}')
        self.decay_rate_per_s = float(decay_rate_per_s)
        model = problem.model
        self.problem = problem
        self.period_s = 1.0 / control_rate_hz
        self.regulated = np.asarray(model.fixed_final_indices, dtype=int)
        self.target = np.asarray(model.target, dtype=float)[self.regulated]
        self.lower = np.asarray(model.control_lower, dtype=float)
        self.upper = np.asarray(model.control_upper, dtype=float)
        tolerances = state_tolerances(problem)[self.regulated]
        if not np.all(np.isfinite(tolerances)):
            raise ValueError(f'{problem.name}: a regulated state has no success tolerance')
        self.state_weights = 1.0 / tolerances ** 2
        self.attitude_pace_s = float(attitude_pace_s)
        self.lqr_weights = self.state_weights.copy()  # Q's diagonal: Bryson's, or with the attitude pace
        if self.attitude_pace_s:
            if not model.angular_rate_indices:
                raise ValueError(f'{problem.name}: the attitude pace needs an angular-rate tolerance')
            angle, rate = (float(problem.tolerance_vector[i]) for i in (2, 3))
            paced = 1.0 / max(rate, angle / self.attitude_pace_s) ** 2
            for i in model.angular_rate_indices:
                self.lqr_weights[int(np.flatnonzero(self.regulated == i)[0])] = paced
        free = [i for i in range(model.n_state) if i not in set(self.regulated.tolist())]
        self.parameter_indices = np.asarray(free, dtype=int)
        self._gains: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        group_of = np.full(model.n_state, -1, dtype=np.int64)
        for index, group in enumerate(problem.distance_groups):
            group_of[list(group)] = index
        self._group_of = group_of[self.regulated]
        self._group_tolerances = np.asarray(problem.tolerance_vector, dtype=float)
        self._reference_parameters = np.asarray(
            [model.initial_area_upper[i] for i in free], dtype=float)  # a scale for the mass buckets

    def _bucket(self, parameters: np.ndarray) -> tuple[int, ...]:
        return tuple(int(round(math.log(max(p, 1e-12) / ref) / math.log1p(MASS_BUCKET)))
                     for p, ref in zip(parameters, self._reference_parameters))

    def _full_state(self, regulated: np.ndarray, parameters: np.ndarray) -> np.ndarray:
        x = np.empty(self.problem.model.n_state)
        x[self.regulated] = regulated
        x[self.parameter_indices] = parameters
        return x

    def _derivative(self, regulated: np.ndarray, u: np.ndarray, parameters: np.ndarray) -> np.ndarray:
        x = self._full_state(regulated, parameters)
        return self.problem.model.state_derivative(x, u)[self.regulated]

    def hover_control(self, *, parameters: np.ndarray) -> np.ndarray:
        """u_h: the control that holds the target at the free states ``parameters`` (the mass [kg]); ValueError
        where none lies within the control box."""
        model = self.problem.model
        guess = np.clip(np.asarray(model.control_guess, dtype=float) if model.control_guess is not None
                        else (self.lower + self.upper) / 2.0, self.lower, self.upper)
        scale = self.upper - self.lower
        solution = scipy.optimize.least_squares(
            lambda u: self._derivative(self.target, u, parameters) / np.sqrt(self.state_weights),
            guess, bounds=(self.lower, self.upper), x_scale=scale, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        residual = self._derivative(self.target, solution.x, parameters) * np.sqrt(self.state_weights)
        if not np.all(np.abs(residual) * self.period_s < 1e-6):
            raise ValueError(f'{self.problem.name}: no control within the box holds the target '
                             f'(residual {residual.tolist()} tolerance units per second)')
        return solution.x

    def gain(self, *, parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_h (m,), K (m, r), Δu (m,)) at the free states ``parameters``, from the cache of its mass bucket."""
        key = self._bucket(parameters)
        if key not in self._gains:
            self._gains[key] = self._design(np.asarray(parameters, dtype=float))
        return self._gains[key]

    def _design(self, parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u_hover = self.hover_control(parameters=parameters)
        b, a_d, b_d = self._discrete_model(u_hover=u_hover, parameters=parameters)
        room = self._linear_room(u_hover=u_hover, b=b, parameters=parameters)
        q, weights_u = np.diag(self.lqr_weights), np.diag(1.0 / room ** 2)
        bound = 1.0
        if self.decay_rate_per_s:  # the design on (A_d, B_d) / ρ puts the eigenvalues of A_d − B_d K within ρ
            bound = math.exp(-self.decay_rate_per_s * self.period_s)
            a_d, b_d = a_d / bound, b_d / bound
        try:
            p = scipy.linalg.solve_discrete_are(a_d, b_d, q, weights_u)
        except (np.linalg.LinAlgError, ValueError) as error:
            raise ValueError(f'{self.problem.name}: the linearisation at the target is not stabilisable '
                             f'({error})') from error
        k = np.linalg.solve(weights_u + b_d.T @ p @ b_d, b_d.T @ p @ a_d)
        if self.decay_rate_per_s:
            a_d, b_d = a_d * bound, b_d * bound
        closed_loop = np.abs(np.linalg.eigvals(a_d - b_d @ k))
        if not np.all(closed_loop < bound):
            raise ValueError(f'{self.problem.name}: the regulator does not stabilise the target '
                             f'(closed-loop |eigenvalues| up to {closed_loop.max():.6f})')
        return u_hover, k, room

    def _discrete_model(self, *, u_hover: np.ndarray, parameters: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, A_d, B_d): the linearisation at the target and hover (central differences, SI) and its zero-order-hold
        discretisation over the control period."""
        model = self.problem.model
        r, m = self.regulated.size, model.n_control
        steps_x = DIFFERENCE_STEP * model.scales[self.regulated]
        steps_u = DIFFERENCE_STEP * (self.upper - self.lower)
        a = np.empty((r, r))
        for j in range(r):
            e = np.zeros(r)
            e[j] = steps_x[j]
            a[:, j] = (self._derivative(self.target + e, u_hover, parameters)
                       - self._derivative(self.target - e, u_hover, parameters)) / (2.0 * steps_x[j])
        b = np.empty((r, m))
        for j in range(m):
            e = np.zeros(m)
            e[j] = steps_u[j]
            b[:, j] = (self._derivative(self.target, u_hover + e, parameters)
                       - self._derivative(self.target, u_hover - e, parameters)) / (2.0 * steps_u[j])
        block = np.zeros((r + m, r + m))
        block[:r, :r], block[:r, r:] = a, b
        discrete = scipy.linalg.expm(block * self.period_s)
        return b, discrete[:r, :r], discrete[:r, r:]

    def closed_loop_eigenvalues(self, *, parameters: np.ndarray) -> np.ndarray:
        """The eigenvalues of A_d − B_d K (r,) of the unsaturated regulator at the free states ``parameters``."""
        u_hover, k, _ = self.gain(parameters=parameters)
        _, a_d, b_d = self._discrete_model(u_hover=u_hover, parameters=np.asarray(parameters, dtype=float))
        return np.linalg.eigvals(a_d - b_d @ k)

    def reach_time(self, state: np.ndarray, *, horizon_s: float, floor_m: float) -> float | None:
        """[s] When the regulator, flown from ``state`` (SI) on the model's dynamics with its gain at that mass
        (module docstring, "The reach"), first enters the success region; None when it does not within
        ``horizon_s`` [s] or goes below the altitude ``floor_m`` [m] first."""
        x = np.asarray(state, dtype=float)
        model = self.problem.model
        u_hover, k, room = self.gain(parameters=x[self.parameter_indices])
        step = _compiled_rollout(model)(
            x, np.asarray(model.scales, dtype=float), self.period_s / model.time_scale_s, self.regulated,
            self.target, k, u_hover, -room, room, self.lower, self.upper, self._group_of, self._group_tolerances,
            int(model.altitude_index), float(floor_m), int(math.floor(horizon_s / self.period_s + 1e-9)))
        return None if step < 0 else step * self.period_s

    def _linear_room(self, *, u_hover: np.ndarray, b: np.ndarray, parameters: np.ndarray) -> np.ndarray:
        """Δu (m,): per control, the deviation from hover up to which the linear model holds (module docstring)."""
        model = self.problem.model
        bound_room = np.minimum(u_hover - self.lower, self.upper - u_hover)
        bound_room = np.where(bound_room > 0.0, bound_room, (self.upper - self.lower) / 2.0)
        base = self._derivative(self.target, u_hover, parameters)
        room = bound_room.copy()
        for j in range(model.n_control):
            def nonlinear(delta: float) -> bool:
                e = np.zeros(model.n_control)
                e[j] = delta
                linear = b @ e
                for sign in (1.0, -1.0):
                    u = np.clip(u_hover + sign * e, self.lower, self.upper)
                    true = self._derivative(self.target, u, parameters) - base
                    if np.linalg.norm(true - sign * linear) > LINEAR_TOLERANCE * np.linalg.norm(linear):
                        return True
                return False

            if nonlinear(bound_room[j]):
                low, high = 0.0, bound_room[j]
                for _ in range(40):
                    middle = (low + high) / 2.0
                    low, high = (low, middle) if nonlinear(middle) else (middle, high)
                room[j] = max(low, 1e-6 * (self.upper[j] - self.lower[j]))
        return room

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        u_hover, k, room = self.gain(parameters=x[self.parameter_indices])
        deviation = np.clip(-(k @ (x[self.regulated] - self.target)), -room, room)
        return np.clip(u_hover + deviation, self.lower, self.upper)


_REGULATORS: dict[tuple, TerminalRegulator] = {}


def shared_regulator(*, problem: Problem, control_rate_hz: float, decay_rate_per_s: float = 0.0,
                     attitude_pace_s: float = 0.0) -> TerminalRegulator:
    """The process's one ``TerminalRegulator`` of ``problem`` at ``control_rate_hz``, ``decay_rate_per_s`` and
    ``attitude_pace_s`` (its gains kept over landings), designed at the upper mass of A on first use, so that a bad
    model fails when the policy is built."""
    key = ((problem.name, float(control_rate_hz)) + ((float(decay_rate_per_s),) if decay_rate_per_s else ())
           + (('pace', float(attitude_pace_s)) if attitude_pace_s else ()))
    if key not in _REGULATORS:
        regulator = TerminalRegulator(problem=problem, control_rate_hz=control_rate_hz,
                                      decay_rate_per_s=decay_rate_per_s, attitude_pace_s=attitude_pace_s)
        regulator.gain(parameters=np.asarray(
            [problem.model.initial_area_upper[i] for i in regulator.parameter_indices], dtype=float))
        _REGULATORS[key] = regulator
    return _REGULATORS[key]


class TerminalHandoverPolicy:
    """``policy`` outside the radius ``radius_tu`` around the target, the ``TerminalRegulator`` inside half of it,
    blended between (module docstring): SI state (n,) -> control (m,). Stateless unless ``hold`` or the reach.

    :param policy: the network (or any policy), SI state -> control.
    :param problem: the landing problem.
    :param control_rate_hz: [Hz] the control rate (the regulator's hold period).
    :param radius_tu: d_o > 0, the distance to the target [tolerance units] where the handover begins.
    :param hold: the regulator's share never decreases over the landing (module docstring; the policy then keeps
        state: one per landing, or ``reset``); False: stateless.
    :param reach_horizon_s: [s] > 0: the regulator takes, for the rest of the landing, the first receding state
        (or one below the target and climbing) from which it enters the success region within this time, flown on the model (module docstring, "The
        reach"; the policy then keeps state); 0: off.
    :param reach_pace_s: [s] > 0, with the reach: the reach's tests and the landings it takes are flown by a
        regulator with this attitude pace (``TerminalRegulator``; the radius's blend keeps Bryson's); 0: Bryson's.
    :param reach_receding: only receding and climbing-below states are tested (the reach as documented); False: every state not yet
        handed over is (the alternative that takes normal approaches too; a rollout at every tick).
    :param decay_rate_per_s: [1/s] ≥ 0: the regulator's prescribed degree of stability (``TerminalRegulator``;
        module docstring, "The decay rate"); 0: the Bryson design alone, bit for bit.
    :param stall_s: [s] > 0: the regulator takes, for the rest of the landing, the first state within
        ``stall_radius_tu`` of the target whose closest approach has not improved for this long (module docstring,
        "The stall"; the policy then keeps state); 0: off.
    :param stall_radius_tu: [tolerance units] > 0 with the stall: where it is watched.
    :raises ValueError: a radius that is not positive and finite, a reach horizon that is negative or not finite, a
        reach pace without a reach; the regulator's errors.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], problem: Problem, control_rate_hz: float,
                 radius_tu: float, hold: bool = False, reach_horizon_s: float = 0.0,
                 reach_receding: bool = True, decay_rate_per_s: float = 0.0, stall_s: float = 0.0,
                 stall_radius_tu: float = 0.0, reach_pace_s: float = 0.0) -> None:
        if not (math.isfinite(radius_tu) and radius_tu > 0.0):
            raise ValueError(f'the terminal radius must be a positive number of tolerance units, not {radius_tu!r}')
        if not (math.isfinite(reach_horizon_s) and reach_horizon_s >= 0.0):
            raise ValueError(f'the terminal reach must be a non-negative number of seconds, not {reach_horizon_s!r}')
        if reach_pace_s and not reach_horizon_s:
            raise ValueError('the reach pace needs a terminal reach')
        if not (math.isfinite(stall_s) and stall_s >= 0.0):
            raise ValueError(f'the terminal stall must be a non-negative number of seconds, not {stall_s!r}')
        if stall_s and not (math.isfinite(stall_radius_tu) and stall_radius_tu > 0.0):
            raise ValueError(f'the terminal stall needs a positive radius in tolerance units, not {stall_radius_tu!r}')
        self.policy = policy
        self.problem = problem
        self.radius_tu = float(radius_tu)
        self.stall_s, self.stall_radius_tu = float(stall_s), float(stall_radius_tu)
        self._period_s = 1.0 / float(control_rate_hz)
        self.closest_tu, self.since_closest_s = math.inf, 0.0  # with the stall: the closest approach, time since
        self.hold = bool(hold)
        self.held_weight = 0.0  # with the hold: the largest share reached over the landing
        self.reach_horizon_s = float(reach_horizon_s)
        self.floor_m = float(problem.episode_limits.floor_altitude_m)
        self.reached_at: np.ndarray | None = None  # with the reach: the state (SI) where the regulator took over
        self.taken_by_reach = False  # the reach (not the stall) took it: the reach pace's regulator flies it
        self.reach_receding = bool(reach_receding)
        model = problem.model
        self._altitude = int(model.altitude_index)
        self._climb = model.state_names.index('vz') if 'vz' in model.state_names else None
        self._target_altitude = float(np.nan_to_num(np.asarray(model.target, dtype=float))[self._altitude])
        self.last_distance = math.inf  # with the reach: the distance [tolerance units] of the state shown before
        target = np.nan_to_num(np.asarray(problem.model.target, dtype=float))
        self._position, self._velocity = (np.asarray(problem.distance_groups[i], dtype=int) for i in (0, 1))
        self._target_position, self._target_velocity = target[self._position], target[self._velocity]
        self.regulator = shared_regulator(problem=problem, control_rate_hz=control_rate_hz,
                                          decay_rate_per_s=decay_rate_per_s)
        self.reach_regulator = (shared_regulator(problem=problem, control_rate_hz=control_rate_hz,
                                                 decay_rate_per_s=decay_rate_per_s, attitude_pace_s=reach_pace_s)
                                if reach_pace_s else self.regulator)
        if self.reach_horizon_s:  # compile the model's rollout now (about a second), not at the first test in flight
            self.reach_regulator.reach_time(np.asarray(problem.model.initial_area_upper, dtype=float),
                                      horizon_s=self.regulator.period_s, floor_m=self.floor_m)

    def reset(self) -> None:
        """Forget the share held and the reach (a new landing)."""
        self.held_weight = 0.0
        self.reached_at = None
        self.taken_by_reach = False
        self.last_distance = math.inf
        self.closest_tu, self.since_closest_s = math.inf, 0.0

    def weight(self, state: np.ndarray) -> float:
        """w ∈ [0, 1]: the regulator's share of the command at ``state`` (SI), without the hold."""
        distance = float(self.problem.tolerance_units_distance(np.asarray(state, dtype=float))) / self.radius_tu
        return min(max(2.0 * (1.0 - distance), 0.0), 1.0)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        check_one_state(x, what='the terminal handover')
        w = self.weight(x)
        if self.reach_horizon_s and self.reached_at is None:
            distance = float(self.problem.tolerance_units_distance(x))
            receding = distance > self.last_distance and float(
                np.dot(x[self._position] - self._target_position, x[self._velocity] - self._target_velocity)) > 0.0
            self.last_distance = distance
            climbing_below = (self._climb is not None and x[self._altitude] < self._target_altitude
                              and x[self._climb] > 0.0)
            if w < 1.0 and (receding or climbing_below or not self.reach_receding) and self.reach_regulator.reach_time(
                    x, horizon_s=self.reach_horizon_s, floor_m=self.floor_m) is not None:
                self.reached_at, self.taken_by_reach = x.copy(), True
        if self.stall_s and self.reached_at is None:
            distance = float(self.problem.tolerance_units_distance(x))
            if distance <= self.stall_radius_tu:
                if distance < self.closest_tu * (1.0 - STALL_PROGRESS):
                    self.closest_tu, self.since_closest_s = distance, 0.0
                else:
                    self.since_closest_s += self._period_s
                    if self.since_closest_s >= self.stall_s - 1e-9 and not self.problem.in_success_region(x):
                        self.reached_at = x.copy()
        if self.reached_at is not None:
            if self.taken_by_reach and self.reach_regulator is not self.regulator:
                return self.reach_regulator(x)
            w = 1.0
        if self.hold:
            w = self.held_weight = max(self.held_weight, w)
        if w == 0.0:
            return self.policy(x)
        regulated = self.regulator(x)
        if w == 1.0:
            return regulated
        return w * regulated + (1.0 - w) * np.asarray(self.policy(x), dtype=float)
