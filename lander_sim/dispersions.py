"""Flight dispersions: what separates a flown landing from the perfect world of the model.

One definition, shared by the offline flights (``lander_guidance.evaluation.closed_loop.fly``) and ``sim_node``.
A ``DispersionSet`` holds 1σ values; a landing draws its constant errors from a seed (``LandingErrors``) and a
``DispersedPlant`` flies it: what the guidance is shown, what the actuators do with its command, and the true
dynamics. How each error enters (docs/robustness.md):

- navigation noise: the guidance sees x̂_k = x_true(t_k - latency) + n_k, n_k ~ N(0, diag σ²) per state (SI),
  a function of the landing's seed and the tick k alone (``tick_noise``): a state shown again at the same tick (a
  simulator re-sending it while it waits for the controller) is the same observation; the state latency L and the
  control delay D are exact, whole control periods plus a fraction (``split_period``): the state shown is the true
  state at t_k - L, interpolated linearly between the two ticks around it when L is not a whole number of periods;
  a command given at t_k acts from t_k + D on, so over a period the actuators apply the command due before it for
  D's fraction of the period and the one due now for the rest (each integrated over its own sub-interval);
  until a command has come through the delay, the actuators hold the simulator's initial control (the lower
  control bound clipped to zero).
- actuator errors (constant per landing): the thrust fraction applied is (1 + ε_T) u1; the steering control
  (QUAD, RWSC: pitch rate; SSC: thrust direction; TVR: gimbal angle) is (1 + ε_s) u2 + b, the bias b drawn in
  SI (rad/s or rad) and converted to control units. The command is clipped to the bounds first; what the
  actuators make of it is not (a thrust 2 % high is 2 % high at full throttle too).
- knowledge errors (constant per landing): the guidance's model is the nominal one, the truth differs.
  Mass: with a mass state (the landers), the navigation reports (1 + ε_m) m_true; the QUAD has no mass state, its
  true mass is (1 + ε_m) × 1 kg, i.e. a thrust acceleration 1/(1 + ε_m) of the believed one. Isp: the true
  exhaust speed is (1 + ε_Isp) c2, the mass flow 1/(1 + ε_Isp) of the nominal (landers only). Gravity: the true
  one is (1 + ε_g) g.

The success test and the episode rule (``EpisodeMonitor``) see the true state only.

A landing is reproducible: ``landing_seed(seed, index)`` names landing ``index`` of a run seeded ``seed``; its
constant errors come from the first child of that seed sequence and the noise of tick k from child k of the
second, so the errors do not depend on how long the landing lasts, nor the noise of a tick on how often the state
was shown before.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from lander_sim.models import LandingModel
from lander_sim.models import quad, rwsc
from lander_sim.problems import Problem

NO_DISPERSIONS = 'none'
DEFAULT_DISPERSIONS = 'default'
DISPERSION_LEVELS = (0.0, 0.5, 1.0, 2.0)  # the levels the robustness curve is drawn at (× the default set)

# SI of one unit of the steering control u2, per model: QUAD and RWSC pitch rate [rad/s], SSC direction and TVR
# gimbal angle [rad]
STEERING_UNIT = {'quad': quad.C2, 'rwsc': rwsc.C3_RAD_S, 'ssc': 1.0, 'tvr': 1.0}
STEERING_NAME = {'quad': 'pitch rate [rad/s]', 'rwsc': 'pitch rate [rad/s]', 'ssc': 'thrust direction [rad]',
                 'tvr': 'gimbal angle [rad]'}
MASS_STATE = 'm'


class DispersionError(ValueError):
    """A dispersion set that cannot be read or does not fit the problem."""


@dataclass(frozen=True, kw_only=True)
class DispersionSet:
    """1σ dispersions of one problem (SI; fractions where a ``_sigma`` scales a quantity).

    ``navigation_sigma``: state name -> σ of the navigation noise [SI unit of the state]; states not named
    have none. ``state_latency_s`` and ``control_delay_s`` [s] are deterministic.
    """

    name: str = 'custom'
    navigation_sigma: dict[str, float] = field(default_factory=dict)
    state_latency_s: float = 0.0
    control_delay_s: float = 0.0
    thrust_scale_sigma: float = 0.0  # ε_T, fraction
    steering_bias_sigma: float = 0.0  # b, SI unit of the steering control (STEERING_UNIT)
    steering_scale_sigma: float = 0.0  # ε_s, fraction
    mass_sigma: float = 0.0  # ε_m, fraction
    isp_sigma: float = 0.0  # ε_Isp, fraction
    gravity_sigma: float = 0.0  # ε_g, fraction

    def __post_init__(self) -> None:
        for name, value in self._values():
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0.0):
                raise DispersionError(f'{name} must be a finite number >= 0, got {value!r}')

    def _values(self):
        for f in fields(self):
            if f.name == 'name':
                continue
            if f.name == 'navigation_sigma':
                yield from ((f'navigation_sigma.{k}', v) for k, v in self.navigation_sigma.items())
            else:
                yield f.name, getattr(self, f.name)

    @property
    def is_zero(self) -> bool:
        return all(value == 0.0 for _, value in self._values())

    def scaled(self, level: float) -> DispersionSet:
        """Every σ, the latency and the delay times ``level`` (≥ 0); the name notes the level."""
        if not (math.isfinite(level) and level >= 0.0):
            raise DispersionError(f'dispersion level must be finite and >= 0, got {level!r}')
        values = {f.name: getattr(self, f.name) * level for f in fields(self)
                  if f.name not in ('name', 'navigation_sigma')}
        return replace(self, name=f'{self.name} x{level:g}',
                       navigation_sigma={k: v * level for k, v in self.navigation_sigma.items()}, **values)

    def checked_for(self, model: LandingModel) -> DispersionSet:
        """Self, after checking that every entry exists for ``model``; DispersionError otherwise."""
        unknown = sorted(set(self.navigation_sigma) - set(model.state_names))
        if unknown:
            raise DispersionError(f'navigation_sigma: {", ".join(unknown)} not a state of {model.name} '
                                  f'({", ".join(model.state_names)})')
        if self.isp_sigma and MASS_STATE not in model.state_names:
            raise DispersionError(f'isp_sigma: {model.name} has no propellant (no mass state)')
        return self

    def as_dict(self) -> dict:
        """The set as its YAML file would hold it (plus its name)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out['navigation_sigma'] = dict(self.navigation_sigma)
        return out


# Default sets (1σ), reasons in docs/robustness.md. A small quadcopter: visual-inertial or RTK-GNSS navigation
# (2 cm, 2 cm/s), an AHRS pitch (0.2°), 10 ms estimator latency and 10 ms motor response, thrust known to 2 %
# (battery sag, propeller wear), a gyro-bias-limited rate loop (0.01 rad/s, 1 % scale), payload mass to 2 %.
QUAD_DEFAULT = DispersionSet(
    name='quad default', navigation_sigma={'x': 0.02, 'z': 0.02, 'vx': 0.02, 'vz': 0.02, 'theta': math.radians(0.2)},
    state_latency_s=0.01, control_delay_s=0.01, thrust_scale_sigma=0.02, steering_bias_sigma=0.01,
    steering_scale_sigma=0.01, mass_sigma=0.02)
# A lunar lander: terrain-relative navigation to the site (2 m) with Doppler-lidar velocity (5 cm/s), star tracker
# and gyros (1e-4 rad, 1e-5 rad/s), 20 ms latency and 20 ms engine/actuator delay, throttle calibration 1 %,
# Isp 1 % (engine acceptance spread), propellant gauging 1 % of the mass, local gravity 0.1 % (mascons).
_LANDER_NAVIGATION = {'x': 2.0, 'z': 2.0, 'vx': 0.05, 'vz': 0.05}
_LANDER_COMMON = dict(state_latency_s=0.02, control_delay_s=0.02, thrust_scale_sigma=0.01, steering_scale_sigma=0.01,
                      mass_sigma=0.01, isp_sigma=0.01, gravity_sigma=0.001)
DEFAULT_SETS: dict[str, DispersionSet] = {
    'quad': QUAD_DEFAULT,
    # the thrust direction is pointed by the attitude system: 0.1° bias
    'ssc': DispersionSet(name='ssc default', navigation_sigma=_LANDER_NAVIGATION,
                         steering_bias_sigma=math.radians(0.1), **_LANDER_COMMON),
    # the wheel-driven pitch rate: 1e-4 rad/s bias (gyro bias of a tactical-grade IMU)
    'rwsc': DispersionSet(name='rwsc default', navigation_sigma={**_LANDER_NAVIGATION, 'theta': 1e-4},
                          steering_bias_sigma=1e-4, **_LANDER_COMMON),
    # the gimbal: 0.01° alignment bias (the attitude tolerance is 0.02°)
    'tvr': DispersionSet(name='tvr default', navigation_sigma={**_LANDER_NAVIGATION, 'theta': 1e-4, 'omega': 1e-5},
                         steering_bias_sigma=math.radians(0.01), **_LANDER_COMMON),
}


def default_dispersions(problem: Problem) -> DispersionSet:
    """The documented default set of ``problem``'s model."""
    return DEFAULT_SETS[problem.model.name]


def read_dispersions(path: str | Path, *, problem: Problem) -> DispersionSet:
    """A dispersion set from a YAML file: a mapping of ``DispersionSet`` field names (all optional, 0 when left
    out), ``navigation_sigma`` a mapping of state names. DispersionError for an unreadable or malformed file, an
    unknown key or a value that is not a number >= 0."""
    import yaml

    path = Path(path)
    try:
        content = yaml.safe_load(path.read_text())
    except OSError as error:
        raise DispersionError(f'{path}: cannot read ({error.strerror or error})') from error
    except yaml.YAMLError as error:
        raise DispersionError(f'{path}: not valid YAML ({error})') from error
    if content is None:
        content = {}
    if not isinstance(content, dict):
        raise DispersionError(f'{path}: a mapping of dispersion names to values is needed, got {type(content).__name__}')
    known = {f.name for f in fields(DispersionSet)} - {'name'}
    unknown = sorted(str(k) for k in content if k not in known)
    if unknown:
        raise DispersionError(f'{path}: unknown key(s) {", ".join(unknown)}; known: {", ".join(sorted(known))}')
    navigation = content.get('navigation_sigma', {}) or {}
    if not isinstance(navigation, dict):
        raise DispersionError(f'{path}: navigation_sigma must map state names to σ, got {navigation!r}')
    try:
        dispersions = DispersionSet(name=path.stem, **{**content, 'navigation_sigma': dict(navigation)})
        return dispersions.checked_for(problem.model)
    except DispersionError as error:
        raise DispersionError(f'{path}: {error}') from None


def resolve_dispersions(spec: str, *, problem: Problem) -> DispersionSet:
    """'none' (no dispersions), 'default' (``default_dispersions``) or the path of a YAML file."""
    if spec == NO_DISPERSIONS:
        return DispersionSet(name=NO_DISPERSIONS)
    if spec == DEFAULT_DISPERSIONS:
        return default_dispersions(problem)
    return read_dispersions(spec, problem=problem)


def landing_seed(seed: int, index: int = 0) -> np.random.SeedSequence:
    """The seed sequence of landing ``index`` of a run seeded ``seed`` (both integers >= 0)."""
    if int(seed) != seed or int(index) != index or seed < 0 or index < 0:
        raise DispersionError(f'dispersion seed and landing index must be integers >= 0, got {seed!r}, {index!r}')
    return np.random.SeedSequence([int(seed), int(index)])


def landing_streams(seed: np.random.SeedSequence) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """The two child sequences of a landing's seed (its constant errors, its noise), the same at every call
    (``SeedSequence.spawn`` would give new children each time)."""
    return tuple(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, child)) for child in (0, 1))


def tick_noise(noise_seed: np.random.SeedSequence, *, tick: int, n_state: int) -> np.ndarray:
    """The standard normals (n_state,) of tick ``tick`` (>= 0) of a landing's noise stream (``landing_streams``),
    the same however often and in whatever order the ticks are asked for."""
    tick_seed = np.random.SeedSequence(noise_seed.entropy, spawn_key=(*noise_seed.spawn_key, int(tick)))
    return np.random.default_rng(tick_seed).standard_normal(n_state)


@dataclass(frozen=True, kw_only=True)
class LandingErrors:
    """The constant errors of one landing: the factors and offsets of the module docstring (ε as 1 + ε)."""

    thrust_scale: float
    steering_scale: float
    steering_bias: float  # control units of u2
    mass_ratio: float  # believed / true mass
    isp_ratio: float  # true / nominal exhaust speed
    gravity_ratio: float  # true / nominal gravity

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def draw_errors(*, dispersions: DispersionSet, model: LandingModel,
                rng: np.random.Generator) -> LandingErrors:
    """One landing's constant errors, drawn in a fixed order (one standard normal each)."""
    z = rng.standard_normal(6)
    d = dispersions
    return LandingErrors(thrust_scale=1.0 + d.thrust_scale_sigma * z[0],
                         steering_scale=1.0 + d.steering_scale_sigma * z[1],
                         steering_bias=d.steering_bias_sigma * z[2] / STEERING_UNIT[model.name],
                         mass_ratio=1.0 + d.mass_sigma * z[3],
                         isp_ratio=1.0 + d.isp_sigma * z[4],
                         gravity_ratio=1.0 + d.gravity_sigma * z[5])


def landing_errors(*, dispersions: DispersionSet, model: LandingModel,
                   seed: np.random.SeedSequence) -> LandingErrors:
    """The constant errors of the landing seeded ``seed`` (``landing_seed``): those its ``DispersedPlant`` flies."""
    constants_seed, _ = landing_streams(seed)
    return draw_errors(dispersions=dispersions, model=model, rng=np.random.default_rng(constants_seed))


PERIOD_FRACTION_TOLERANCE = 1e-9  # a fraction of a period this close to 0 or 1 is taken as a whole period


def split_period(duration_s: float, rate_hz: float) -> tuple[int, float]:
    """A latency or delay [s] as (whole control periods n, fraction f of one more, 0 <= f < 1): duration =
    (n + f) / rate; fractions within ``PERIOD_FRACTION_TOLERANCE`` of a whole number are that number."""
    periods = duration_s * rate_hz
    whole = math.floor(periods)
    fraction = periods - whole
    if fraction < PERIOD_FRACTION_TOLERANCE:
        return whole, 0.0
    if fraction > 1.0 - PERIOD_FRACTION_TOLERANCE:
        return whole + 1, 0.0
    return whole, fraction


_COMPILED: dict[str, object] = {}


def _compiled_true_propagator(model: LandingModel):
    """numba function (x_model, u, dt_model, steps, (dv_index, dv_offset, m_index, flow_factor)) -> x_model: RK4
    (``integrator.compile_rk4``) on the model's dynamics with ``dv_offset`` added to d(state dv_index)/dt and
    d(state m_index)/dt times ``flow_factor`` (m_index < 0: none); with offset 0 and factor 1 it gives the bits of the
    nominal propagator."""
    if model.name in _COMPILED:
        return _COMPILED[model.name]
    import numba

    from lander_sim.integrator import compile_rk4

    dynamics = numba.njit(model.dynamics)

    @numba.njit
    def derivative(x, u, out, parameters):
        dynamics(x, u, out)
        dv_index, m_index = int(parameters[0]), int(parameters[2])
        out[dv_index] = out[dv_index] + parameters[1]
        if m_index >= 0:
            out[m_index] = out[m_index] * parameters[3]

    _COMPILED[model.name] = compile_rk4(derivative)
    return _COMPILED[model.name]


class DispersedPlant:
    """One dispersed landing: the true state, what the guidance is shown, and the actuators.

    Per tick: ``observation()`` (the state the guidance sees), then ``advance(command)`` (the true state one
    control period later). ``state`` is the true state (SI).

    :param problem: the landing problem (its model is the nominal one the guidance believes).
    :param dispersions: the 1σ set (``DispersionSet.checked_for`` the model).
    :param seed: this landing's seed sequence (``landing_seed``).
    :param initial_state: x_0, SI.
    :param control_rate_hz: control rate [Hz]; latency and delay are whole periods of it.
    :param physics_dt_s: largest RK4 step [s].
    :raises DispersionError: a set that does not fit the model; ValueError for bad rates.
    """

    def __init__(self, *, problem: Problem, dispersions: DispersionSet, seed: np.random.SeedSequence,
                 initial_state: np.ndarray, control_rate_hz: float, physics_dt_s: float) -> None:
        from lander_sim.integrator import Propagator

        model = problem.model
        self.model = model
        self.dispersions = dispersions.checked_for(model)
        self.errors = landing_errors(dispersions=dispersions, model=model, seed=seed)
        self._noise_seed = landing_streams(seed)[1]
        self.tick = 0  # control periods advanced
        self._sigma = np.array([dispersions.navigation_sigma.get(name, 0.0) for name in model.state_names])
        self.latency_ticks, self.latency_fraction = split_period(dispersions.state_latency_s, control_rate_hz)
        self.delay_ticks, self.delay_fraction = split_period(dispersions.control_delay_s, control_rate_hz)
        period = 1.0 / control_rate_hz
        nominal = Propagator(model=model, duration=period, physics_dt=physics_dt_s)
        self._steps, self._dt_model, self._scales = nominal.steps, nominal._dt_model, model.scales
        if self.delay_fraction:  # the period in two: the earlier command's fraction, then the current one's
            first = Propagator(model=model, duration=self.delay_fraction * period, physics_dt=physics_dt_s)
            rest = Propagator(model=model, duration=(1.0 - self.delay_fraction) * period, physics_dt=physics_dt_s)
            self._split = ((first.steps, first._dt_model), (rest.steps, rest._dt_model))
        self._propagate = _compiled_true_propagator(model)
        e = self.errors
        has_mass = MASS_STATE in model.state_names
        self._m_index = model.state_names.index(MASS_STATE) if has_mass else -1
        self._dv_index = model.velocity_indices[-1]  # vertical speed
        gravity_si = float(model.parameters['gravity_m_s2'])
        acceleration_unit = model.scales[self._dv_index] / model.time_scale_s
        self._dv_offset = -(e.gravity_ratio - 1.0) * gravity_si / acceleration_unit
        self._parameters = np.array([self._dv_index, self._dv_offset, self._m_index, 1.0 / e.isp_ratio], dtype=float)
        # the guidance's mass belief (landers), or the true quad mass as a thrust acceleration factor
        self._thrust_factor = e.thrust_scale if has_mass else e.thrust_scale / e.mass_ratio
        self._observed_offset_ratio = np.ones(model.n_state)
        if has_mass:
            self._observed_offset_ratio[self._m_index] = e.mass_ratio
        self._lower = np.asarray(model.control_lower, dtype=float)
        self._upper = np.asarray(model.control_upper, dtype=float)
        self.state = np.asarray(initial_state, dtype=float)
        self._history = collections.deque([self.state] * (self.latency_ticks + 2), maxlen=self.latency_ticks + 2)
        initial_control = model.clip_control(np.zeros(model.n_control))
        self._commands = collections.deque([initial_control] * self.delay_ticks)
        self._due = self.applied(initial_control)  # what the actuators apply at the start of the next period
        self.last_applied: np.ndarray = self._due

    def observation(self) -> np.ndarray:
        """The state the guidance sees at this tick: delayed, believed, noisy (SI); the same at every call within
        a tick."""
        noise = tick_noise(self._noise_seed, tick=self.tick, n_state=self.model.n_state)
        seen = self._history[1]  # x_true(t_k - n T)
        if self.latency_fraction:  # between it and the tick before
            seen = (1.0 - self.latency_fraction) * seen + self.latency_fraction * self._history[0]
        return seen * self._observed_offset_ratio + self._sigma * noise

    def applied(self, command: np.ndarray) -> np.ndarray:
        """What the actuators make of a command already within the bounds (control units)."""
        u = np.array(command, dtype=float)
        u[0] = u[0] * self._thrust_factor
        u[1] = u[1] * self.errors.steering_scale + self.errors.steering_bias
        return u

    def advance(self, command: np.ndarray) -> np.ndarray:
        """Take the guidance's command (clipped to the bounds), apply the ones due over the next control period
        (delayed; with a fractional delay the earlier one first, for its fraction) on the true dynamics, and
        return the true state (SI). ``last_applied`` is the period's mean applied control."""
        command = np.clip(np.asarray(command, dtype=float), self._lower, self._upper)
        self._commands.append(command)
        current = self.applied(self._commands.popleft())
        earlier, self._due = self._due, current
        x = self.state
        if not (np.isfinite(x).all() and np.isfinite(current).all() and np.isfinite(earlier).all()):
            x = np.full_like(x, np.nan)
        elif self.delay_fraction:
            (steps_a, dt_a), (steps_b, dt_b) = self._split
            y = self._propagate(x / self._scales, earlier, dt_a, steps_a, self._parameters)
            x = self._propagate(y, current, dt_b, steps_b, self._parameters) * self._scales
        else:
            x = self._propagate(x / self._scales, current, self._dt_model, self._steps, self._parameters) * self._scales
        f = self.delay_fraction
        self.last_applied = current if not f else f * earlier + (1.0 - f) * current
        self.state = x
        self._history.append(x)
        self.tick += 1
        return x


def replay_true_states(*, problem: Problem, dispersions: DispersionSet, seed: np.random.SeedSequence,
                       initial_state: np.ndarray, commands: np.ndarray, control_rate_hz: float,
                       physics_dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The true states (K+1, n) [SI] and the applied controls (K, m) of a dispersed landing, from its K commands
    (as recorded from the guidance): the true dynamics do not depend on the navigation noise, so the same set,
    seed and commands give the same true flight."""
    plant = DispersedPlant(problem=problem, dispersions=dispersions, seed=seed, initial_state=initial_state,
                           control_rate_hz=control_rate_hz, physics_dt_s=physics_dt_s)
    states, applied = [plant.state], []
    for command in np.asarray(commands, dtype=float):
        states.append(plant.advance(command))
        applied.append(plant.last_applied)
    return np.array(states), np.array(applied).reshape(-1, problem.model.n_control)
