"""``dnn_node``: the guidance node: the trained policy, or a baseline law, as a ROS 2 node (numpy only: torch is
never imported).

Laws (parameter ``law``, ``lander_guidance.baselines.laws``): 'dnn' (the default: the network of ``model_dir``),
'zem-zev', 'mpc' and 'convex' (SSC-MOC only); the executables ``zem_zev_node``, ``mpc_node`` and ``convex_node`` are
this node with that law as the default, under the same node name, so the problems' parameter files apply to each.
A baseline loads no model: ``problem`` names its problem ('' = quad-qc). ``thrust_margin`` (a fraction of the
maximum thrust, 0 = off; the 'dnn' law on a lander only) flies the network with that reserve on its final burn
(``lander_guidance.learning.margin``); ``thrust_margin_rule`` 'final-burn' latches it over the final burn
(``lander_guidance.learning.final_burn``; it keeps the burn's phase, and starts afresh at each /lander/episode).
``compensated_delay_s`` [s] (the known state latency plus control delay,
whole periods of ``rate_hz``; 0 = off; any law) asks the law at its state predicted that far ahead
with the commands in flight (``lander_guidance.learning.prediction``; it keeps them, and starts afresh at each
/lander/episode). ``navigation_filter`` ('' = off; 'default' or a dispersion YAML file, as the simulator's
``dispersions``; the 'dnn' law only) asks the network at the navigation state filtered by a Kalman filter designed for
that set (``lander_guidance.learning.filtering``; one per landing, afresh at each /lander/episode).
``terminal_radius_tu`` (tolerance units, 0 = off; the 'dnn' law only) hands the network over to a linear-quadratic
regulator about hover at the target within that distance of it (``lander_guidance.learning.terminal``; stateless);
with it, ``terminal_reach_s`` (s, 0 = off) lets the regulator take the landing over from the first state its own model
brings into the success region within that time (the reach; it keeps that, and starts afresh at each /lander/episode);
``terminal_decay_per_s`` (1/s, 0 = off) designs the regulator for that degree of stability, and ``terminal_stall_s``
(s, 0 = off) with ``terminal_stall_radius_tu`` lets it take the landing over once the closest approach within that
radius has not improved for that long (the stall; kept, afresh at each /lander/episode).
with the reach, ``terminal_reach_pace_s`` (s, 0 = Bryson's weights) flies it with a regulator whose angular-rate weight
is relaxed so that one tolerance unit of attitude is worth nulling in that time (TVR).
``fallback_model`` ('' = off; a problem's name, its shipped network, or a model directory; the 'dnn' law only) flies
a landing that starts farther than ``fallback_radius_tu`` (tolerance units) from the network's data domain (TVR: a
vertical descent) with that network instead, decided on the mean state shown over the first ``fallback_window_s`` (s)
(``lander_guidance.learning.domain_guard``; the choice is kept, afresh at each /lander/episode).
``thrust_estimate`` ('' = off; 'default' or a dispersion YAML file; the 'dnn' law on the QUAD and the landers)
corrects the network for the thrust acceleration estimated in flight, its prior, noise and latency plus delay that
set's (``lander_guidance.learning.thrust_estimate``, ``lander_thrust_estimate``; one per landing, afresh at each /lander/episode). The laws that keep a plan ('mpc',
'convex') count calls in control periods of ``rate_hz`` [Hz] (the simulator's control rate in lockstep) and start
a fresh plan at each /lander/episode message (the next landing of a campaign). A state sent again with the stamp
just answered (a lockstep simulator re-sending it) is answered with the same control, without a new guidance step.

Topics (reliable, depth 1000 unless ``qos_reliable``/``qos_depth`` say otherwise: ``lander_sim.qos``):

- ``/lander/state`` (in, ``sensor_msgs/JointState``): ``name`` = the model's state names (an empty list is read
  positionally), ``position`` = the state in SI units (quad: x [m], z [m], vx [m/s], vz [m/s], theta [rad]).
- ``/lander/control`` (out, ``sensor_msgs/JointState``): ``name`` = the control names (['u1', 'u2']), ``effort`` =
  the controls clipped to their bounds, ``header.stamp`` = stamp of the answered state, ``header.frame_id`` copied.

Triggers: 'state' answers every valid state at once (lockstep simulation); 'timer' publishes at ``rate_hz`` from
the latest valid state.

Messages are taken and sent serialized (``lander_sim.joint_state_cdr``): the same JointStates on the
wire, without building a Python message for each.

Input checks: a message that is not a readable JointState, a state of the wrong size, with names that differ
from the model's, or with non-finite values is rejected (logged, throttled): no control is computed from it (in
'timer' mode the last valid state is used).
A state outside the envelope still gets a finite clipped control, with a throttled warning. The envelope is, per
state component, the hull of two boxes: target ± ``envelope_scale`` × (largest distance from the target to a bound
of the initialization area A), and the training states' mean ± ``envelope_sigmas`` standard deviations (stored with
the model; the optimal descents from A reach speeds well beyond A's). A non-finite policy output is never
published (the checks: ``lander_guidance.nodes.guidance_checks``).

Stale state: when no valid state has come for longer than ``state_timeout_s`` of wall time (a simulator that died
or hangs), no control is published (the 'timer' trigger stops answering its last state), with one warning per
outage; the first valid state after it resumes publishing (logged once). See docs/faults.md.

States are taken only once ``min_control_subscribers`` readers (the simulator and the recorder, in a supervised run)
are matched on /lander/control, so that no answered control goes unrecorded.

A missing or corrupt model directory: an error on stderr and exit status 1 before spinning.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from lander_guidance.baselines.laws import LAWS, check_law, keeps_landing_state, make_policy
from lander_guidance.learning.final_burn import idle_rule_note
from lander_guidance.learning.policy import PolicyLoadError, default_model_dir, load_policy
from lander_guidance.nodes.guidance_checks import StaleStateWatch, StateCheck, check_control, check_state, outside
from lander_sim.dispersions import resolve_dispersions
from lander_sim.joint_state_cdr import JointStateData, JointStateLayout, JointStateReader
from lander_sim.qos import RELIABLE_QOS, declare_loop_qos
from lander_sim.problems import Problem, get_problem
from lander_sim.spinning import run_node

STATE_TOPIC = '/lander/state'
CONTROL_TOPIC = '/lander/control'
EPISODE_TOPIC = '/lander/episode'
DEFAULT_PROBLEM = 'quad-qc'
TRIGGERS = ('state', 'timer')
REJECTION_LOG_PERIOD_S = 1.0  # wall time [s] between two warnings of one kind of refused state


def state_envelope(problem: Problem, policy, *, scale: float, sigmas: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the envelope box in SI units (see the module docstring); ``policy`` None (a baseline
    law, no training states): the box around the target alone."""
    m = problem.model
    target = np.asarray(m.target, dtype=float)
    reach = np.maximum(np.abs(np.asarray(m.initial_area_lower) - target),
                       np.abs(np.asarray(m.initial_area_upper) - target))
    lower, upper = target - scale * reach, target + scale * reach
    if policy is None:
        return lower, upper
    data_lower, data_upper = policy.input_box(sigmas=sigmas)
    return np.minimum(lower, data_lower), np.maximum(upper, data_upper)


def _descriptor(description: str, kind: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, type=kind, read_only=True)


class DnnNode(Node):
    """Answers states with the policy's controls; see the module docstring.

    :raises PolicyLoadError: the model directory is missing or corrupt.
    :raises ValueError: bad parameters (unknown problem, a model of another problem, unknown trigger).
    """

    def __init__(self, *, default_law: str = 'dnn') -> None:
        super().__init__('dnn_node')
        p = ParameterType
        self.declare_parameter('law', default_law, _descriptor(
            f"guidance law: {', '.join(repr(law) for law in LAWS)} (convex: ssc-moc only); 'dnn' reads model_dir",
            p.PARAMETER_STRING))
        self.declare_parameter('model_dir', '', _descriptor(
            "model directory (model.json + weights.npz); '' = the shipped model of the problem", p.PARAMETER_STRING))
        self.declare_parameter('problem', '', _descriptor(
            f"problem name; '' = the model's (or {DEFAULT_PROBLEM!r} to find the shipped model)", p.PARAMETER_STRING))
        self.declare_parameter('rate_hz', 100.0, _descriptor("publication rate [Hz] of the 'timer' trigger", p.PARAMETER_DOUBLE))
        self.declare_parameter('trigger', 'timer', _descriptor("'timer' (publish at rate_hz from the latest state) or 'state' (answer each state at once: lockstep simulation)", p.PARAMETER_STRING))
        self.declare_parameter('state_timeout_s', 1.0, _descriptor('wall time [s] without a valid state after which no control is published (warned once per outage)', p.PARAMETER_DOUBLE))
        self.declare_parameter('envelope_scale', 3.0, _descriptor('envelope half-size [multiples of the initial-area reach from the target]', p.PARAMETER_DOUBLE))
        self.declare_parameter('min_control_subscribers', 0, _descriptor('matched readers [count] of /lander/control needed before states are taken', p.PARAMETER_INTEGER))
        self.declare_parameter('envelope_sigmas', 4.0, _descriptor('envelope: also mean ± this many standard deviations of the training states', p.PARAMETER_DOUBLE))
        self.declare_parameter('thrust_margin', 0.0, _descriptor('dnn law: thrust held in reserve for the final burn [fraction of the maximum thrust c1, 0 = off; landers only] (lander_guidance.learning.margin)', p.PARAMETER_DOUBLE))
        self.declare_parameter('thrust_margin_rule', 'stateless', _descriptor("dnn law: how thrust_margin is flown: 'stateless' (state by state on the stopping curve of the weaker engine) or 'final-burn' (latched over the final burn, spent at its end; afresh at each /lander/episode) (lander_guidance.learning.final_burn)", p.PARAMETER_STRING))
        self.declare_parameter('terminal_radius_tu', 0.0, _descriptor('dnn law: distance to the target within which the network hands over to a linear-quadratic regulator about hover there [tolerance units; 0 = off] (lander_guidance.learning.terminal)', p.PARAMETER_DOUBLE))
        self.declare_parameter('terminal_reach_s', 0.0, _descriptor('dnn law, with terminal_radius_tu: the regulator takes the landing over from the first state its own model brings into the success region within this horizon [s; 0 = off] (lander_guidance.learning.terminal)', p.PARAMETER_DOUBLE))
        self.declare_parameter('terminal_decay_per_s', 0.0, _descriptor('dnn law, with terminal_radius_tu: the regulator designed for this degree of stability, every closed-loop eigenvalue within exp(-rate T) [1/s; 0 = the Bryson design alone] (lander_guidance.learning.terminal)', p.PARAMETER_DOUBLE))
        self.declare_parameter('terminal_stall_s', 0.0, _descriptor('dnn law, with terminal_radius_tu and terminal_stall_radius_tu: the regulator takes the landing over once its closest approach within that radius has not improved for this long [s; 0 = off] (lander_guidance.learning.terminal)', p.PARAMETER_DOUBLE))
        self.declare_parameter('terminal_stall_radius_tu', 0.0, _descriptor('dnn law, with terminal_stall_s: the distance to the target within which the stall is watched [tolerance units]', p.PARAMETER_DOUBLE))
        self.declare_parameter('terminal_reach_pace_s', 0.0, _descriptor("dnn law, with terminal_reach_s: the reach is flown by a regulator whose angular-rate weight is relaxed so that one tolerance unit of attitude is worth nulling in this time [s; 0 = Bryson's weights; TVR] (lander_guidance.learning.terminal)", p.PARAMETER_DOUBLE))
        self.declare_parameter('fallback_model', '', _descriptor("dnn law: the network flown instead from a landing that starts outside the network's data domain: a problem's name (its shipped model) or a model directory ('' = off) (lander_guidance.learning.domain_guard)", p.PARAMETER_STRING))
        self.declare_parameter('fallback_radius_tu', 0.0, _descriptor("dnn law, with fallback_model: the radius of the network's data domain around its walk starts' pinned states [tolerance units]", p.PARAMETER_DOUBLE))
        self.declare_parameter('fallback_window_s', 0.0, _descriptor('dnn law, with fallback_model: the mean of the states shown over this first part of a landing decides which network flies it [s; 0 = the first state]', p.PARAMETER_DOUBLE))
        self.declare_parameter('compensated_delay_s', 0.0, _descriptor('any law: the known state latency plus control delay [s], whole periods of rate_hz; the law is asked at the state predicted that far ahead (0 = off) (lander_guidance.learning.prediction)', p.PARAMETER_DOUBLE))
        self.declare_parameter('navigation_filter', '', _descriptor("dnn law: the dispersion set the navigation filter is designed for: 'default' (the problem's), or a YAML file of the sim_node dispersions format; its navigation_sigma [SI unit of each state: m, m/s, rad, rad/s] is the measurement noise, its thrust, mass, Isp, gravity [fractions] and steering [fraction; rad/s or rad] sigmas the process noise; the network is asked at the filtered state ('' = off) (lander_guidance.learning.filtering)", p.PARAMETER_STRING))

        self.declare_parameter('thrust_estimate', '', _descriptor("dnn law, QUAD and landers: the dispersion set the thrust estimate is designed for: 'default' (the problem's), or a YAML file of the sim_node dispersions format; its thrust_scale_sigma and mass_sigma [fractions] the prior of the thrust acceleration factor (a lander's isp_sigma and gravity_sigma too), its navigation_sigma of vx, vz [m/s] (and m [kg]) the noise, its state_latency_s plus control_delay_s [s] the delay it pairs states and commands over; the QUAD: the network's thrust is divided by the estimate and, time-optimal, the network is asked at the state whose braking matches it; a lander: the chain is shown the mass whose nominal engine is the estimated one ('' = off) (lander_guidance.learning.thrust_estimate, lander_thrust_estimate)", p.PARAMETER_STRING))

        gp = self.get_parameter
        problem_name = gp('problem').value
        model_dir = gp('model_dir').value or str(default_model_dir(problem_name or DEFAULT_PROBLEM))
        self.trigger = gp('trigger').value
        self.rate_hz = float(gp('rate_hz').value)
        self.state_timeout_s = float(gp('state_timeout_s').value)
        if self.trigger not in TRIGGERS:
            raise ValueError(f'trigger must be one of {TRIGGERS}, got {self.trigger!r}')
        if not (self.rate_hz > 0 and self.state_timeout_s > 0):
            raise ValueError('rate_hz and state_timeout_s must be > 0')

        self.law = gp('law').value
        if self.law == 'dnn':
            self.policy = load_policy(Path(model_dir))
            if problem_name and problem_name != self.policy.problem:
                raise ValueError(f'model {model_dir} is for problem {self.policy.problem!r}, not {problem_name!r}')
            self.problem = get_problem(problem_name or self.policy.problem)
            if tuple(self.policy.state_columns) != tuple(self.problem.model.state_names):
                raise ValueError(f'model {model_dir} reads states {list(self.policy.state_columns)}, '
                                 f'problem {self.problem.name} has {list(self.problem.model.state_names)}')
            network = self.policy
        else:
            self.problem = get_problem(problem_name or DEFAULT_PROBLEM)
            check_law(self.law, problem=self.problem.name)
            self.policy = network = None
            model_dir = 'none'
        self.model = self.problem.model
        self.thrust_margin = float(gp('thrust_margin').value)
        self.thrust_margin_rule = str(gp('thrust_margin_rule').value)  # checked by make_policy below
        self.compensated_delay_s = float(gp('compensated_delay_s').value)  # checked by make_policy below
        self.terminal_radius_tu = float(gp('terminal_radius_tu').value)  # checked by make_policy below
        self.terminal_reach_s = float(gp('terminal_reach_s').value)  # checked by make_policy below
        self.terminal_decay_per_s = float(gp('terminal_decay_per_s').value)  # checked by make_policy below
        self.terminal_stall_s = float(gp('terminal_stall_s').value)  # checked by make_policy below
        self.terminal_stall_radius_tu = float(gp('terminal_stall_radius_tu').value)  # checked by make_policy below
        self.terminal_reach_pace_s = float(gp('terminal_reach_pace_s').value)  # checked by make_policy below
        self.fallback_model = str(gp('fallback_model').value)  # checked by make_policy below
        self.fallback_radius_tu = float(gp('fallback_radius_tu').value)
        self.fallback_window_s = float(gp('fallback_window_s').value)
        filter_spec = gp('navigation_filter').value
        self.navigation_filter = (resolve_dispersions(filter_spec, problem=self.problem) if filter_spec else None)
        estimate_spec = gp('thrust_estimate').value
        self.thrust_estimate = (resolve_dispersions(estimate_spec, problem=self.problem) if estimate_spec else None)
        estimate = self.thrust_estimate  # paired over its own latency plus delay
        estimate_delay_s = None if estimate is None else estimate.state_latency_s + estimate.control_delay_s
        self._new_policy = lambda: make_policy(law=self.law, problem=self.problem, dnn=network, optimal=None,
                                               control_rate_hz=self.rate_hz, thrust_margin=self.thrust_margin,
                                               thrust_margin_rule=self.thrust_margin_rule,
                                               compensated_delay_s=self.compensated_delay_s,
                                               navigation_filter=self.navigation_filter,
                                               terminal_radius_tu=self.terminal_radius_tu,
                                               terminal_reach_s=self.terminal_reach_s,
                                               terminal_decay_per_s=self.terminal_decay_per_s,
                                               terminal_stall_s=self.terminal_stall_s,
                                               terminal_stall_radius_tu=self.terminal_stall_radius_tu,
                                               terminal_reach_pace_s=self.terminal_reach_pace_s,
                                               fallback_model=self.fallback_model,
                                               fallback_radius_tu=self.fallback_radius_tu,
                                               fallback_window_s=self.fallback_window_s,
                                               thrust_estimate=self.thrust_estimate,
                                               thrust_estimate_delay_s=estimate_delay_s)
        self.policy = self._new_policy()
        self.envelope = state_envelope(self.problem, network, scale=float(gp('envelope_scale').value),
                                       sigmas=float(gp('envelope_sigmas').value))
        self._answered: tuple[tuple[int, int], list[float]] | None = None  # the last stamp answered, its control
        self.episode_sub = (self.create_subscription(String, EPISODE_TOPIC, self._on_episode, RELIABLE_QOS)
                            if keeps_landing_state(law=self.law, compensated_delay_s=self.compensated_delay_s,
                                                   navigation_filter=self.navigation_filter,
                                                   thrust_estimate=self.thrust_estimate,
                                                   thrust_margin=self.thrust_margin,
                                                   thrust_margin_rule=self.thrust_margin_rule,
                                                   terminal_radius_tu=self.terminal_radius_tu,
                                                   terminal_reach_s=self.terminal_reach_s,
                                                   terminal_stall_s=self.terminal_stall_s,
                                                   fallback_model=self.fallback_model)
                            else None)

        self._latest: JointStateData | None = None  # the last valid state message
        self._latest_x: np.ndarray | None = None
        self._read_state = JointStateReader('position')
        self._control_layout = JointStateLayout(frame_id='', name=self.model.control_names, field='effort',
                                                n_values=self.model.n_control)
        self.rejected_states = 0
        self._rejection_logged: dict[str, float] = {}  # kind of refusal -> wall time [s] it was last logged
        self.watch = StaleStateWatch(timeout_s=self.state_timeout_s, now=time.monotonic())
        self.loop_qos = declare_loop_qos(self)  # /lander/state and /lander/control (lander_sim.qos)
        self.control_pub = self.create_publisher(JointState, CONTROL_TOPIC, self.loop_qos)
        # The state subscription waits for the control readers (e.g. simulator and recorder): a simulator that
        # sees this node on its state topic then knows that every control it answers reaches them all.
        self.min_control_subscribers = int(gp('min_control_subscribers').value)
        self.state_sub = None
        self.subscribe_timer = self.create_timer(0.02, self._on_subscribe_check)
        self._on_subscribe_check()
        self.timeout_timer = self.create_timer(min(self.state_timeout_s / 4.0, 0.25), self._on_timeout_check)
        self.rate_timer = (self.create_timer(1.0 / self.rate_hz, self._on_rate_timer)
                           if self.trigger == 'timer' else None)
        margin = f', thrust margin {self.thrust_margin:g} ({self.thrust_margin_rule})' if self.thrust_margin else ''
        if self.compensated_delay_s:
            margin += f', state predicted {self.compensated_delay_s:g} s ahead'
        if self.navigation_filter is not None:
            margin += f', navigation filtered for {self.navigation_filter.name!r}'
        if self.terminal_radius_tu:
            margin += f', terminal regulator within {self.terminal_radius_tu:g} tolerance units'
            if self.terminal_reach_s:
                margin += f' or its {self.terminal_reach_s:g} s reach'
            if self.terminal_reach_pace_s:
                margin += f' (attitude pace {self.terminal_reach_pace_s:g} s)'
            if self.terminal_stall_s:
                margin += f' or a {self.terminal_stall_s:g} s stall within {self.terminal_stall_radius_tu:g}'
            if self.terminal_decay_per_s:
                margin += f', designed to decay at {self.terminal_decay_per_s:g}/s'
        if self.thrust_estimate is not None:
            margin += f', thrust estimated for {self.thrust_estimate.name!r}'
        if self.fallback_model:
            margin += (f', {self.fallback_model} flies the landings that start beyond {self.fallback_radius_tu:g} '
                       f'tolerance units of its domain (on their mean over {self.fallback_window_s:g} s)')
        self.get_logger().info(f'law {self.law}, model {model_dir} ({self.problem.name}), trigger {self.trigger}'
                               f'{margin}')
        idle_rule = idle_rule_note(thrust_margin=self.thrust_margin, rule=self.thrust_margin_rule)
        if self.law == 'dnn' and idle_rule is not None:
            self.get_logger().warning(f'{idle_rule}: set thrust_margin > 0 for it to act')

    def _on_subscribe_check(self) -> None:
        try:
            if self.state_sub is None and self.control_pub.get_subscription_count() >= self.min_control_subscribers:
                self.state_sub = self.create_subscription(JointState, STATE_TOPIC, self._on_state, self.loop_qos,
                                                          raw=True)
                self.subscribe_timer.cancel()
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'subscription check failed: {error!r}', throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ checks (lander_guidance.nodes.guidance_checks)

    def _parse_state(self, data: bytes) -> StateCheck:
        """The checked state of serialized JointState; a refusal is counted and logged (at most once a second
        for each kind of refusal)."""
        checked = check_state(data, read=self._read_state, state_names=self.model.state_names)
        if not checked.ok:
            self.rejected_states += 1
            now = time.monotonic()
            if now - self._rejection_logged.get(checked.kind, -math.inf) >= REJECTION_LOG_PERIOD_S:
                self._rejection_logged[checked.kind] = now
                self.get_logger().warning(f'rejecting state: {checked.problem} ({self.rejected_states} so far)')
        return checked

    def _publish_control(self, msg: JointStateData, x: np.ndarray) -> None:
        stamp = (msg.sec, msg.nanosec)
        if self.trigger == 'state' and self._answered is not None and self._answered[0] == stamp:
            self._send(msg, self._answered[1])  # the same state sent again: the same answer, no new step
            return
        if outside(x, self.envelope):
            self.get_logger().warning(f'state {x.tolist()} outside the envelope; control may be poor',
                                      throttle_duration_sec=1.0)
        checked = check_control(self.policy(x), lower=self.model.control_lower, upper=self.model.control_upper)
        if checked.u is None:
            self.get_logger().error(f'{checked.problem} for {x.tolist()}; nothing published',
                                    throttle_duration_sec=1.0)
            return
        self._answered = (stamp, checked.u.tolist())
        self._send(msg, self._answered[1])

    def _send(self, msg: JointStateData, u: list[float]) -> None:
        """Publish ``u`` stamped (and framed) as the answered state ``msg``."""
        layout = self._control_layout
        if layout.frame_id != msg.frame_id:  # the header is the answered state's
            layout = self._control_layout = JointStateLayout(frame_id=msg.frame_id, name=layout.name,
                                                             field='effort', n_values=layout.n_values)
        self.control_pub.publish(layout.encode(msg.sec, msg.nanosec, u))

    # ------------------------------------------------------------------ callbacks

    def _on_state(self, data: bytes) -> None:
        try:
            checked = self._parse_state(data)
            if not checked.ok:
                return
            self._latest, self._latest_x = checked.msg, checked.x
            self.watch.seen(time.monotonic())
            if self.trigger == 'state':
                self._publish_control(checked.msg, checked.x)
        except Exception as error:  # noqa: BLE001 (a callback must never end spinning)
            self.get_logger().error(f'state callback failed: {error!r}', throttle_duration_sec=1.0)

    def _on_episode(self, _msg: String) -> None:
        """A landing is over: the next one starts with a fresh plan (the laws that keep one)."""
        try:
            self.policy = self._new_policy()
            self._answered = None
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'new {self.law} plan failed: {error!r}', throttle_duration_sec=1.0)

    def _on_rate_timer(self) -> None:
        try:
            if self._latest is not None and not self.watch.stale(time.monotonic()):
                self._publish_control(self._latest, self._latest_x)
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'timer callback failed: {error!r}', throttle_duration_sec=1.0)

    def _on_timeout_check(self) -> None:
        try:
            now = time.monotonic()
            event = self.watch.update(now)
            if event == 'stale':
                what = 'no valid state yet' if self._latest is None else 'no valid state'
                self.get_logger().warning(f'{what} on {STATE_TOPIC} for {self.watch.silence(now):.1f} s '
                                          f'(state_timeout_s {self.state_timeout_s:g}): no control is published '
                                          'until states come again')
            elif event == 'fresh' and self.watch.outages:
                self.get_logger().info(f'valid states on {STATE_TOPIC} again: publishing resumed')
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'timeout check failed: {error!r}', throttle_duration_sec=1.0)


def main(args: list[str] | None = None, *, default_law: str = 'dnn') -> int:
    """Spin the node; exit status 1 when the model cannot be loaded or a parameter is bad."""
    return run_node(name='dnn_node', make_node=lambda: DnnNode(default_law=default_law), args=args,
                    startup_errors=(PolicyLoadError, ValueError), startup_status=1)


def main_zem_zev(args: list[str] | None = None) -> int:
    """``zem_zev_node``: the guidance node flying ZEM/ZEV by default."""
    return main(args, default_law='zem-zev')


def main_mpc(args: list[str] | None = None) -> int:
    """``mpc_node``: the guidance node re-planning by the indirect solver by default."""
    return main(args, default_law='mpc')


def main_convex(args: list[str] | None = None) -> int:
    """``convex_node``: the guidance node flying the lossless-convexification plan by default (SSC-MOC)."""
    return main(args, default_law='convex')


if __name__ == '__main__':
    sys.exit(main())
