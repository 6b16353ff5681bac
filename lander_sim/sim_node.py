"""``sim_node``: simulates one landing run of a problem's model and publishes its state.

Topics (all reliable; /lander/state and /lander/control as ``qos_reliable``/``qos_depth`` say,
``lander_sim.qos``):

- ``/lander/state`` (out, ``sensor_msgs/JointState``): ``header.stamp`` = simulated time t_k = k / control_rate_hz,
  ``header.frame_id`` = 'landing_site', ``name`` = the model's state names (quad: x, z, vx, vz, theta),
  ``position`` = the state values in SI units (m, m, m/s, m/s, rad); ``velocity`` and ``effort`` empty.
- ``/lander/control`` (in, ``sensor_msgs/JointState``): ``name`` = ['u1', 'u2'], ``effort`` = the controls
  (quad: thrust fraction, pitch-rate fraction), ``header.stamp`` = stamp of the state it answers.
- ``/clock`` (out, ``rosgraph_msgs/Clock``, with ``publish_clock``): the simulated time of each published state,
  sent right after it. A supervised run (``lander run``, ``lander campaign``) turns it off: nothing there reads it
  (the states carry their stamps) and it would cost each lockstep tick a third message out and one more into the
  recorder.
- ``/lander/episode`` (out, ``std_msgs/String``): at the end of each landing, JSON with ``reason`` ('crash',
  'target', 'time limit', 'non-finite state', 'startup timeout'), ``t`` [s], ``state`` (SI), ``state_names``,
  ``ticks``, ``episode`` (its index), ``start_t`` [s] (the stamp of its tick 0), ``control_rate_hz``, ``last``
  and counters.

Campaigns: ``initial_states`` (N × n_state values, flattened) runs N landings one after another in the same
process, without a new start-up: the stamps keep increasing (landing i's tick k is stamped
start_t_i + k / rate, start_t_(i+1) = start_t_i + (ticks_i + 1) / rate), so a recording holds them all and
``start_t``, ``ticks`` and ``control_rate_hz`` cut it back into landings; each landing's monitor runs on its own time k / rate.

Stepping (identical to the offline closed-loop evaluation): at tick k the state x_k is published with stamp t_k,
the control u_k is taken, x_{k+1} = hold_and_propagate(x_k, u_k, 1/rate, physics_dt) (zero-order hold), then
``EpisodeMonitor.update(t_{k+1}, x_{k+1})`` (``update(0, x_0)`` at the start); when it says the run is over, the final
state and the episode message are published and the node exits with status 0.

The state goes out and the control comes in serialized (``lander_sim.joint_state_cdr``): the same
JointStates on the wire, without building a Python message for each.

Clock modes: 'lockstep' advances only when the control whose stamp equals t_k has arrived (deterministic, faster
than real time). 'realtime' steps on a wall timer at the control rate, holding the latest control received
(zero-order hold). Until the first valid control, the held control is zero clipped to the control bounds (quad:
u1 = 0.05, u2 = 0). Non-finite, wrong-size or unreadable controls are logged and ignored (the last control is held).

The first tick waits for its control in both modes (realtime: the wall timer starts with the first valid
control), so that a controller slow to match never leaves the vehicle falling under the default control; until
then tick 0's state is sent again every ``control_timeout_s``.

Missing controls (a controller that died, hangs or restarts; docs/faults.md), after ``control_timeout_s`` [s] of
wall time without a control:

- lockstep, ``control_timeout_action`` 'wait' (the default): the state of the current tick is sent again every
  ``control_timeout_s`` and simulated time stands still until its control comes, so the vehicle never flies on a
  held control and the landing is the one of an uninterrupted run (a restarted controller answers the re-sent
  state). Warned once per outage; its end is logged with its length.
- lockstep, 'hold': the tick is stepped under the last control, one tick per ``control_timeout_s``.
- realtime: the wall timer keeps stepping under the last control; warned once per outage, the end logged.

The episode message counts ``state_resends`` and gives ``longest_hold_s``: the longest run of simulated time
stepped without a fresh control (0 in lockstep 'wait'; about a control period in realtime when all is well).

Dispersions (``lander_sim.dispersions``, off by default): with ``dispersions`` set, /lander/state carries what the
guidance is shown (delayed, noisy, the believed mass), the held control goes through the dispersed actuators and the
true dynamics, and the episode rule, the episode message and its final state use the true state; landing i of the
node draws its errors from ``landing_seed(dispersion_seed, i)``, as the offline flights do.

Before the first tick the node waits (up to ``startup_timeout_s``) for ``min_state_subscribers`` matched
subscriptions on /lander/state, ``min_episode_subscribers`` on /lander/episode (and /clock when published), and in
lockstep for a publisher on /lander/control; it exits with status 1 when they do not appear.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from lander_sim.dispersions import DispersedPlant, DispersionError, landing_seed, resolve_dispersions
from lander_sim.episode import EpisodeMonitor
from lander_sim.integrator import Propagator
from lander_sim.joint_state_cdr import JointStateData, JointStateLayout, JointStateReader
from lander_sim.qos import RELIABLE_QOS, declare_loop_qos
from lander_sim.problems import get_problem
from lander_sim.spinning import run_node

STATE_TOPIC = '/lander/state'
CONTROL_TOPIC = '/lander/control'
EPISODE_TOPIC = '/lander/episode'
CLOCK_TOPIC = '/clock'
FRAME_ID = 'landing_site'
CLOCK_MODES = ('lockstep', 'realtime')
TIMEOUT_ACTIONS = ('wait', 'hold')  # lockstep, no control within control_timeout_s: re-send the state, or step
DEFAULT_INITIAL_STATE = [float('nan')]  # NaN: the problem's default_initial_state (a fixed state in A)
STARTUP_SETTLE_S = 0.3  # wall time [s] between the graph being ready and tick 0, so both ends finish matching
ACK_TIMEOUT_S = 2.0  # wall time [s] to wait for the final episode and clock messages to be acknowledged
STATE_ACK_TIMEOUT_S = 0.3  # the same for the final state [s]


def _descriptor(description: str, kind: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, type=kind, read_only=True)


def stamp_of(t_ns: int) -> Time:
    """builtin_interfaces/Time of an integer time [ns] (non-negative)."""
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


class SimNode(Node):
    """Landing simulator: see the module docstring for topics, stepping and clock modes."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        p = ParameterType
        self.declare_parameter('problem', 'quad-qc', _descriptor('problem name (lander_sim.problems)', p.PARAMETER_STRING))
        self.declare_parameter('initial_state', DEFAULT_INITIAL_STATE, _descriptor(
            'initial state x_0 in SI units, in the order of the model state names (quad: m, m, m/s, m/s, rad); '
            "[NaN]: the problem's fixed default state in A",
            p.PARAMETER_DOUBLE_ARRAY))
        self.declare_parameter('initial_states', [float('nan')], _descriptor(
            'a campaign: N initial states (SI), flattened, landed one after another; [NaN]: initial_state only',
            p.PARAMETER_DOUBLE_ARRAY))
        self.declare_parameter('control_rate_hz', 100.0, _descriptor('control rate [Hz]; tick k is at t = k / rate', p.PARAMETER_DOUBLE))
        self.declare_parameter('physics_dt_s', 0.001, _descriptor('largest integration step [s] (RK4)', p.PARAMETER_DOUBLE))
        self.declare_parameter('clock_mode', 'lockstep', _descriptor("'lockstep' (wait for each control) or 'realtime' (wall timer)", p.PARAMETER_STRING))
        nan = float('nan')  # episode limits: NaN = the problem's own (lander_sim.problems)
        self.declare_parameter('time_limit_s', nan, _descriptor('run length limit [s] of simulated time (NaN: the problem\'s)', p.PARAMETER_DOUBLE))
        self.declare_parameter('after_target_s', nan, _descriptor('simulated time [s] the run goes on after entering the target region (NaN: the problem\'s)', p.PARAMETER_DOUBLE))
        self.declare_parameter('floor_altitude_m', nan, _descriptor('altitude [m] below which the run ends as a crash (NaN: the problem\'s)', p.PARAMETER_DOUBLE))
        self.declare_parameter('control_timeout_s', 1.0, _descriptor('wall time [s] without a control after which control_timeout_action applies (lockstep) or a held control is warned about (realtime)', p.PARAMETER_DOUBLE))
        self.declare_parameter('control_timeout_action', 'wait', _descriptor("lockstep, no control for the tick within control_timeout_s: 'wait' (send its state again; simulated time stands still) or 'hold' (step under the last control)", p.PARAMETER_STRING))
        self.declare_parameter('startup_timeout_s', 30.0, _descriptor('wall time [s] to wait for subscribers and the controller before giving up', p.PARAMETER_DOUBLE))
        self.declare_parameter('min_state_subscribers', 1, _descriptor('matched subscriptions [count] on /lander/state needed to start', p.PARAMETER_INTEGER))
        self.declare_parameter('min_episode_subscribers', 0, _descriptor('matched subscriptions [count] on /lander/episode and /clock needed to start (1 with a recorder)', p.PARAMETER_INTEGER))
        self.declare_parameter('publish_clock', True, _descriptor('publish /clock after each state', p.PARAMETER_BOOL))
        self.declare_parameter('dispersions', 'none', _descriptor(
            "dispersion set: 'none' (off), 'default' (the problem's documented set) or a YAML file; its navigation "
            'noise σ in the SI unit of each state, latency and delay in s, thrust and steering scales and mass, Isp '
            'and gravity errors as fractions (1σ), steering bias in rad/s (pitch rate) or rad (direction, gimbal)',
            p.PARAMETER_STRING))
        self.declare_parameter('dispersion_level', 1.0, _descriptor(
            'factor [1] on every σ, the latency and the delay of the dispersion set', p.PARAMETER_DOUBLE))
        self.declare_parameter('dispersion_seed', 0, _descriptor(
            'seed [integer >= 0] of the dispersions: landing i draws its errors from landing_seed(seed, i)',
            p.PARAMETER_INTEGER))

        gp = self.get_parameter
        self.problem = get_problem(gp('problem').value)
        self.model = self.problem.model
        self.rate_hz = float(gp('control_rate_hz').value)
        self.physics_dt = float(gp('physics_dt_s').value)
        self.clock_mode = gp('clock_mode').value
        self.control_timeout_s = float(gp('control_timeout_s').value)
        self.timeout_action = gp('control_timeout_action').value
        self.startup_timeout_s = float(gp('startup_timeout_s').value)
        self.min_state_subscribers = int(gp('min_state_subscribers').value)
        self.min_episode_subscribers = int(gp('min_episode_subscribers').value)
        overrides = {name: float(gp(name).value) for name in ('time_limit_s', 'after_target_s', 'floor_altitude_m')}
        limits = dataclasses.replace(self.problem.episode_limits,
                                     **{k: v for k, v in overrides.items() if not math.isnan(v)})
        x0 = np.asarray(gp('initial_state').value, dtype=float)
        if x0.shape == (1,) and math.isnan(x0[0]):
            x0 = self.problem.default_initial_state
        if x0.shape != (self.model.n_state,) or not np.all(np.isfinite(x0)):
            raise ValueError(f'initial_state must be {self.model.n_state} finite values '
                             f'({", ".join(self.model.state_names)}), got {list(x0)}')
        campaign = np.asarray(gp('initial_states').value, dtype=float)
        if not (campaign.shape == (1,) and math.isnan(campaign[0])):
            if campaign.size == 0 or campaign.size % self.model.n_state or not np.all(np.isfinite(campaign)):
                raise ValueError(f'initial_states must be N x {self.model.n_state} finite values, flattened; '
                                 f'got {campaign.size} values')
            x0 = campaign.reshape(-1, self.model.n_state)[0]
        self.initial_states = campaign.reshape(-1, self.model.n_state) if campaign.size > 1 else x0[None, :]
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f'clock_mode must be one of {CLOCK_MODES}, got {self.clock_mode!r}')
        if self.timeout_action not in TIMEOUT_ACTIONS:
            raise ValueError(f'control_timeout_action must be one of {TIMEOUT_ACTIONS}, got {self.timeout_action!r}')
        if not (self.rate_hz > 0 and self.physics_dt > 0 and self.control_timeout_s > 0 and limits.time_limit_s > 0):
            raise ValueError('control_rate_hz, physics_dt_s, control_timeout_s and time_limit_s must be > 0')
        if not self.model.in_initial_area(x0):
            self.get_logger().warning(f'initial_state {x0.tolist()} lies outside the initialization area A')

        try:
            dispersions = resolve_dispersions(gp('dispersions').value, problem=self.problem).scaled(
                float(gp('dispersion_level').value))
            self.dispersion_seed = int(gp('dispersion_seed').value)
            landing_seed(self.dispersion_seed)
        except DispersionError as error:
            raise ValueError(str(error)) from None
        self.dispersions = None if dispersions.is_zero else dispersions
        self.plant: DispersedPlant | None = None

        self.limits = limits
        self.episode = 0
        self.tick_offset = 0  # ticks of the earlier landings of a campaign, each plus one
        self._reset(x0)
        self.propagate = Propagator(model=self.model, duration=1.0 / self.rate_hz, physics_dt=self.physics_dt)
        self.propagate(x0, self.u)  # compile the integrator now, not in the first tick's callback (about a second)
        self.done = False
        self.exit_code = 0
        self.control_timeouts = 0
        self.ignored_controls = 0
        self.state_resends = 0
        self._running = False
        self._current_stamp: tuple[int, int] | None = None
        self._waiting_since = 0.0  # wall time [s] the current tick's state was published (lockstep)
        self._ready_since: float | None = None
        self._start_wall = time.monotonic()

        loop_qos = declare_loop_qos(self)  # /lander/state and /lander/control (lander_sim.qos)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, loop_qos)
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, RELIABLE_QOS) if gp('publish_clock').value else None
        self.episode_pub = self.create_publisher(String, EPISODE_TOPIC, RELIABLE_QOS)
        self._state_layout = JointStateLayout(frame_id=FRAME_ID, name=self.model.state_names, field='position',
                                              n_values=self.model.n_state)
        self._read_control = JointStateReader('effort')
        self.control_sub = self.create_subscription(JointState, CONTROL_TOPIC, self._on_control, loop_qos, raw=True)
        self.startup_timer = self.create_timer(0.02, self._on_startup)
        self.tick_timer = None
        self._wall_clock = None  # realtime: the timer that steps, started by the first control
        self.get_logger().info(
            f'{self.problem.name}: x0 = {x0.tolist()}, {self.rate_hz:g} Hz, physics dt {self.physics_dt:g} s, '
            f'{self.clock_mode}')

    def _reset(self, x0: np.ndarray) -> None:
        """The start of a landing: state x0, tick 0, a fresh monitor, the default held control."""
        self._episode_wall_start = time.monotonic()
        self.monitor = EpisodeMonitor(altitude_index=self.model.altitude_index,
                                      in_target=self.problem.in_success_region, limits=self.limits)
        self.x = np.array(x0, dtype=float)
        self.k = 0
        self.u = self.model.clip_control(np.zeros(self.model.n_control))
        self._fresh_control = False  # a control came since the last step
        self._hold_ticks = 0  # ticks stepped in a row without a fresh control
        self.longest_hold_ticks = 0
        self._outage_warned = False
        self._last_control_wall = time.monotonic()
        if self.dispersions is not None:
            self.plant = DispersedPlant(problem=self.problem, dispersions=self.dispersions,
                                        seed=landing_seed(self.dispersion_seed, self.episode), initial_state=self.x,
                                        control_rate_hz=self.rate_hz, physics_dt_s=self.physics_dt)

    # ------------------------------------------------------------------ time and publishing

    def _t_ns(self, k: int) -> int:
        return int(round((self.tick_offset + k) * 1e9 / self.rate_hz))

    def _publish_state(self) -> None:
        stamp = stamp_of(self._t_ns(self.k))
        shown = self.x if self.plant is None else self.plant.observation()
        self.state_pub.publish(self._state_layout.encode(stamp.sec, stamp.nanosec, shown.tolist()))
        self._current_stamp = (stamp.sec, stamp.nanosec)
        self._waiting_since = time.monotonic()
        if self.clock_pub is not None:  # after the state: the controller is not kept waiting for it
            self.clock_pub.publish(Clock(clock=stamp))

    def _finish(self, reason: str) -> None:
        """Publish the episode summary; start the campaign's next landing, or wait (bounded) for the delivery
        of the last messages and let main() return."""
        last = reason == 'startup timeout' or self.episode + 1 >= self.initial_states.shape[0]
        summary = {
            'reason': reason,
            't': self.k / self.rate_hz,
            'state': [float(v) for v in self.x],
            'state_names': list(self.model.state_names),
            'ticks': self.k,
            'episode': self.episode,
            'start_t': self.tick_offset / self.rate_hz,
            'control_rate_hz': self.rate_hz,
            'last': last,
            'problem': self.problem.name,
            'clock_mode': self.clock_mode,
            'target_reached_at': self.monitor.target_reached_at,
            'control_timeouts': self.control_timeouts,
            'ignored_controls': self.ignored_controls,
            'state_resends': self.state_resends,
            'longest_hold_s': self.longest_hold_ticks / self.rate_hz,
            'wall_s': time.monotonic() - self._episode_wall_start,  # from its tick 0 to its end
        }
        self.episode_pub.publish(String(data=json.dumps(summary)))
        if not last:
            self.get_logger().info(f'landing {self.episode} over: {reason} at t = {summary["t"]:.3f} s')
            self.episode += 1
            self.tick_offset += self.k + 1
            self._reset(self.initial_states[self.episode])
            over = self.monitor.update(0.0, self.x)
            self._publish_state()
            if over:
                self._finish(self.monitor.reason)
            return
        for timer in (self.tick_timer, self.startup_timer):
            if timer is not None:
                timer.cancel()
        self._running = False
        # Acknowledgements of the state topic can lag (the controller's reader); the episode and clock readers are
        # the recorder's, whose acknowledgement shows that the last messages were delivered.
        for pub, timeout_s in ((self.episode_pub, ACK_TIMEOUT_S), (self.clock_pub, ACK_TIMEOUT_S),
                               (self.state_pub, STATE_ACK_TIMEOUT_S)):
            if pub is not None and not pub.wait_for_all_acked(Duration(seconds=timeout_s)):
                self.get_logger().debug(f'{pub.topic_name}: not all acknowledged within {timeout_s:g} s')
        self.get_logger().info(f'run over: {reason} at t = {summary["t"]:.3f} s, x = {summary["state"]}')
        self.done = True

    # ------------------------------------------------------------------ callbacks

    def _graph_ready(self) -> bool:
        ready = (self.state_pub.get_subscription_count() >= self.min_state_subscribers
                 and self.episode_pub.get_subscription_count() >= self.min_episode_subscribers
                 and (self.clock_pub is None
                      or self.clock_pub.get_subscription_count() >= self.min_episode_subscribers))
        if self.clock_mode == 'lockstep':
            ready = ready and self.control_sub.get_publisher_count() >= 1
        return ready

    def _on_startup(self) -> None:
        try:
            now = time.monotonic()
            if self._graph_ready():
                self._ready_since = self._ready_since or now
                if now - self._ready_since >= STARTUP_SETTLE_S:
                    self.startup_timer.cancel()
                    self._start_run()
            elif now - self._start_wall > self.startup_timeout_s:
                self.get_logger().error(
                    f'startup timeout after {self.startup_timeout_s:g} s: /lander/state has '
                    f'{self.state_pub.get_subscription_count()} subscribers (need {self.min_state_subscribers}), '
                    f'/lander/episode {self.episode_pub.get_subscription_count()} (need {self.min_episode_subscribers}), '
                    f'/lander/control {self.control_sub.get_publisher_count()} publishers')
                self.exit_code = 1
                self._finish('startup timeout')
            else:
                self._ready_since = None
        except Exception as error:  # noqa: BLE001 (a callback must never end spinning)
            self.get_logger().error(f'startup check failed: {error!r}')

    def _start_run(self) -> None:
        self._running = True
        self._episode_wall_start = self._last_control_wall = time.monotonic()
        # both modes: the watchdog until the first control (realtime: then the wall timer), the run's first tick
        # waits for the controller, whose first control can lag the matching of its subscription
        self.tick_timer = self.create_timer(min(0.05, self.control_timeout_s / 4.0), self._on_watchdog)
        over = self.monitor.update(0.0, self.x)
        self._publish_state()
        if over:
            self._finish(self.monitor.reason)

    def _step(self) -> None:
        """Advance one control period under the held control, publish x_{k+1}, end the run if it is over."""
        self._hold_ticks = 0 if self._fresh_control else self._hold_ticks + 1
        self.longest_hold_ticks = max(self.longest_hold_ticks, self._hold_ticks)
        self._fresh_control = False
        self.x = self.propagate(self.x, self.u) if self.plant is None else self.plant.advance(self.u)
        self.k += 1
        over = self.monitor.update(self.k / self.rate_hz, self.x)
        self._publish_state()
        if over:
            self._finish(self.monitor.reason)

    def _valid_control(self, msg: JointStateData) -> np.ndarray | None:
        u = np.array(msg.effort, dtype=float)
        names = msg.name
        if u.shape != (self.model.n_control,) or (names and names != self.model.control_names):
            problem = f'names {list(names)}, {u.size} efforts (want {list(self.model.control_names)})'
        elif not np.all(np.isfinite(u)):
            problem = f'non-finite efforts {u.tolist()}'
        else:
            return u
        self.ignored_controls += 1
        self.get_logger().warning(f'ignoring control: {problem}; holding {self.u.tolist()}', throttle_duration_sec=1.0)
        return None

    def _on_control(self, data: bytes) -> None:
        try:
            if not self._running:
                return
            try:
                msg = self._read_control(data)
            except ValueError as error:  # no stamp to match: it answers no tick
                self.ignored_controls += 1
                self.get_logger().warning(f'ignoring control: {error}; holding {self.u.tolist()}',
                                          throttle_duration_sec=1.0)
                return
            stamp = (msg.sec, msg.nanosec)
            if self.clock_mode == 'lockstep' and stamp != self._current_stamp:
                return  # an answer to an earlier state (e.g. after a timeout): stale
            u = self._valid_control(msg)
            if u is not None:
                self.u = u
                self._control_arrived()
            if self.clock_mode == 'lockstep':
                self._step()
            elif u is not None and self._waiting_for_first_control:
                self._start_wall_clock()
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'control callback failed: {error!r}', throttle_duration_sec=1.0)

    def _control_arrived(self) -> None:
        now = time.monotonic()
        if self._outage_warned:
            self.get_logger().info(f'controls again after {now - self._last_control_wall:.2f} s of wall time '
                                   f'(t = {self.k / self.rate_hz:.3f} s)')
            self._outage_warned = False
        self._fresh_control = True
        self._last_control_wall = now

    def _warn_outage(self, what: str) -> None:
        """Warn once per outage of the controls."""
        if not self._outage_warned:
            self._outage_warned = True
            self.get_logger().warning(f'no control for {time.monotonic() - self._last_control_wall:.2f} s of wall '
                                      f'time at t = {self.k / self.rate_hz:.3f} s: {what}')

    @property
    def _waiting_for_first_control(self) -> bool:
        return self.clock_mode == 'realtime' and self._wall_clock is None

    def _start_wall_clock(self) -> None:
        """Realtime: tick 0's control has come; from now on the wall timer steps."""
        self.tick_timer.cancel()
        self.tick_timer = self._wall_clock = self.create_timer(1.0 / self.rate_hz, self._on_tick)

    def _on_watchdog(self) -> None:
        try:
            if self._running and time.monotonic() - self._waiting_since > self.control_timeout_s:
                self.control_timeouts += 1
                if self.timeout_action == 'wait' or self._waiting_for_first_control:
                    self._warn_outage('sending the state again every '
                                      f'{self.control_timeout_s:g} s until its control comes')
                    self.state_resends += 1
                    self._publish_state()
                else:
                    self._warn_outage(f'stepping under the held control {self.u.tolist()}, one tick per '
                                      f'{self.control_timeout_s:g} s')
                    self._step()
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'watchdog failed: {error!r}', throttle_duration_sec=1.0)

    def _on_tick(self) -> None:
        try:
            if self._running:
                if time.monotonic() - self._last_control_wall > self.control_timeout_s:
                    self._warn_outage(f'holding {self.u.tolist()}')
                self._step()
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'tick failed: {error!r}', throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    """Run one landing; exit status 0 at the end of a run, 1 on a startup timeout, 2 on bad parameters."""
    return run_node(name='sim_node', make_node=SimNode, args=args, interrupted_status=130,
                    done=lambda node: node.done, exit_status=lambda node: node.exit_code)


if __name__ == '__main__':
    sys.exit(main())
