"""The dispersion model (lander_sim.dispersions): reproducible draws, how each error enters, the YAML format, and
the offline flights with and without it."""
import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_sim.dispersions import (DEFAULT_SETS, DispersedPlant, DispersionError, DispersionSet,
                                    default_dispersions, landing_seed, landing_streams, read_dispersions, resolve_dispersions,
                                    tick_noise)
from lander_sim.integrator import Propagator
from lander_sim.models.moon import C1_N, C2_M_S, GRAVITY_M_S2
from lander_sim.problems import get_problem

SSC_MOC = get_problem('ssc-moc')
QUAD_QC = get_problem('quad-qc')
RATE_HZ = 100.0


def _plant(problem, dispersions, seed=1, x0=None):
    x0 = problem.default_initial_state if x0 is None else x0
    return DispersedPlant(problem=problem, dispersions=dispersions, seed=landing_seed(seed), initial_state=x0,
                          control_rate_hz=RATE_HZ, physics_dt_s=0.001)


def test_the_same_seed_gives_the_same_errors_and_noise_and_another_seed_others():
    dispersions = default_dispersions(SSC_MOC)
    a, b, c = _plant(SSC_MOC, dispersions, 7), _plant(SSC_MOC, dispersions, 7), _plant(SSC_MOC, dispersions, 8)
    assert a.errors == b.errors and a.errors != c.errors
    seen_a, seen_b, seen_c = (_observations(plant, 5) for plant in (a, b, c))
    assert np.array_equal(seen_a, seen_b)
    assert not np.array_equal(seen_a, seen_c)
    # landing 1 of seed 7 is not landing 0 of seed 8 (no overlap between neighbouring seeds)
    assert DispersedPlant(problem=SSC_MOC, dispersions=dispersions, seed=landing_seed(7, 1),
                          initial_state=SSC_MOC.default_initial_state, control_rate_hz=RATE_HZ,
                          physics_dt_s=0.001).errors != c.errors


def _observations(plant, ticks, *, looks=1):
    """What ``plant`` shows over ``ticks`` ticks under a fixed command, looking ``looks`` times a tick (the last look
    kept)."""
    seen = []
    for _ in range(ticks):
        for _ in range(looks):
            shown = plant.observation()
        seen.append(shown)
        plant.advance(np.array([0.5, 0.0]))
    return np.array(seen)


def test_a_state_shown_again_within_a_tick_is_the_same_observation_and_the_flight_does_not_change():
    """The noise is a function of (landing seed, tick): looking three times a tick (a simulator re-sending the
    state while its controller is out) gives the observations and true states of looking once; each tick's noise
    is ``tick_noise`` of the landing's noise stream times σ, and consecutive ticks differ."""
    dispersions = default_dispersions(SSC_MOC)
    once, thrice = _plant(SSC_MOC, dispersions, 7), _plant(SSC_MOC, dispersions, 7)
    seen_once, seen_thrice = _observations(once, 20), _observations(thrice, 20, looks=3)
    assert np.array_equal(seen_once, seen_thrice) and np.array_equal(once.state, thrice.state)
    assert once.tick == 20
    fresh = _plant(SSC_MOC, dispersions, 7)
    sigma = np.array([dispersions.navigation_sigma.get(name, 0.0) for name in SSC_MOC.model.state_names])
    noise = tick_noise(landing_streams(landing_seed(7))[1], tick=0, n_state=5)
    np.testing.assert_array_equal(fresh.observation(), fresh.state * [1, 1, 1, 1, fresh.errors.mass_ratio] + sigma * noise)
    assert np.all(np.abs(np.diff(seen_once[:, :4], axis=0)) > 0)  # noise on x, z, vx, vz changes from tick to tick


def test_a_dispersed_offline_flight_does_not_depend_on_how_often_the_policy_looks():
    """fly() looks once a tick; a policy that reads the plant again gets the same state, so a flight whose every
    tick is shown twice (as through a simulator that re-sends) is the same flight, bit for bit."""
    policy = load_policy(default_model_dir('quad-qc'))
    dispersions = default_dispersions(QUAD_QC).scaled(2.0)
    x0 = QUAD_QC.default_initial_state
    run = fly(problem=QUAD_QC, policy=policy, initial_state=x0, dispersions=dispersions,
              dispersion_seed=landing_seed(9))
    plant = DispersedPlant(problem=QUAD_QC, dispersions=dispersions, seed=landing_seed(9), initial_state=x0,
                           control_rate_hz=RATE_HZ, physics_dt_s=0.001)
    for k, command in enumerate(run.controls):
        plant.observation()
        np.testing.assert_array_equal(plant.observation(), run.observations[k])
        np.testing.assert_array_equal(QUAD_QC.model.clip_control(policy(plant.observation())), command)
        np.testing.assert_array_equal(plant.advance(command), run.states[k + 1])


def test_the_constant_errors_do_not_depend_on_how_many_noise_draws_came_first():
    dispersions = default_dispersions(QUAD_QC)
    a = _plant(QUAD_QC, dispersions, 3)
    _observations(a, 100)
    assert a.errors == _plant(QUAD_QC, dispersions, 3).errors


@pytest.mark.parametrize('name', ['quad-qc', 'ssc-moc'])
def test_zero_dispersions_fly_exactly_the_undispersed_landing(name):
    problem = get_problem(name)
    policy = load_policy(default_model_dir(name))
    x0 = problem.default_initial_state
    plain = fly(problem=problem, policy=policy, initial_state=x0)
    for zero in (DispersionSet(), default_dispersions(problem).scaled(0.0)):
        dispersed = fly(problem=problem, policy=policy, initial_state=x0, dispersions=zero,
                        dispersion_seed=landing_seed(5))
        assert np.array_equal(plain.times, dispersed.times)
        assert np.array_equal(plain.states, dispersed.states)  # bit for bit
        assert np.array_equal(plain.controls, dispersed.controls)
        assert plain.end_reason == dispersed.end_reason


def test_a_dispersed_flight_records_the_true_states_under_the_applied_controls():
    """Navigation noise only changes what the guidance sees: the recorded states are the nominal dynamics
    propagated under the applied controls (which the episode monitor and the success test judge)."""
    policy = load_policy(default_model_dir('quad-qc'))
    noisy = DispersionSet(navigation_sigma={'x': 0.05, 'z': 0.05, 'theta': 0.01})
    run = fly(problem=QUAD_QC, policy=policy, initial_state=QUAD_QC.default_initial_state, dispersions=noisy,
              dispersion_seed=landing_seed(2))
    propagate = Propagator(model=QUAD_QC.model, duration=1.0 / RATE_HZ, physics_dt=0.001)
    x = run.states[0]
    for k, u in enumerate(run.applied_controls):
        x = propagate(x, u)
        np.testing.assert_allclose(run.states[k + 1], x, rtol=0, atol=1e-12)
    assert np.array_equal(run.applied_controls, run.controls)  # no actuator errors, no delay


def test_latency_shows_an_older_state_and_delay_applies_an_older_command():
    dispersions = DispersionSet(state_latency_s=0.03, control_delay_s=0.02)  # 3 and 2 ticks at 100 Hz
    plant = _plant(SSC_MOC, dispersions)
    assert (plant.latency_ticks, plant.delay_ticks) == (3, 2)
    true_states, commands, applied = [plant.state], [], []
    for k in range(6):
        seen = plant.observation()
        np.testing.assert_array_equal(seen, true_states[max(0, k - 3)])
        command = np.array([0.2 + 0.1 * k, 0.01 * k])
        commands.append(command)
        true_states.append(plant.advance(command))
        applied.append(plant.last_applied)
    hold = SSC_MOC.model.clip_control(np.zeros(2))  # the simulator's initial held control
    np.testing.assert_array_equal(applied[0], hold)
    np.testing.assert_array_equal(applied[1], hold)
    for k in range(2, 6):
        np.testing.assert_array_equal(applied[k], commands[k - 2])


def test_knowledge_errors_enter_as_the_true_gravity_exhaust_speed_and_believed_mass():
    """One control period at full thrust, straight up, from rest: v̇z = c1/m - g_true and ṁ = -c1/(c2 (1+ε_Isp))
    (both are constant to first order over 10 ms: |Δm|/m ~ 1e-5); the navigation reports (1+ε_m) m."""
    dispersions = DispersionSet(gravity_sigma=0.01, isp_sigma=0.05, mass_sigma=0.02)
    x0 = np.array([0.0, 1000.0, 0.0, 0.0, 10000.0])
    plant = _plant(SSC_MOC, dispersions, seed=11, x0=x0)
    e = plant.errors
    assert e.gravity_ratio != 1.0 and e.isp_ratio != 1.0 and e.mass_ratio != 1.0
    assert plant.observation()[4] == pytest.approx(e.mass_ratio * 10000.0, rel=1e-15)
    x = plant.advance(np.array([1.0, 0.0]))
    period = 1.0 / RATE_HZ
    mass_flow = C1_N / (C2_M_S * e.isp_ratio)
    assert 10000.0 - x[4] == pytest.approx(mass_flow * period, rel=1e-9)
    mean_mass = 10000.0 - 0.5 * mass_flow * period
    assert x[3] == pytest.approx((C1_N / mean_mass - e.gravity_ratio * GRAVITY_M_S2) * period, rel=1e-6)


def test_actuator_errors_scale_the_thrust_and_bias_and_scale_the_steering():
    dispersions = DispersionSet(thrust_scale_sigma=0.03, steering_scale_sigma=0.02, steering_bias_sigma=0.01)
    plant = _plant(QUAD_QC, dispersions, seed=4)
    e = plant.errors
    u = plant.applied(np.array([1.0, 0.5]))  # at the thrust bound: the error is not clipped away
    assert u[0] == pytest.approx(e.thrust_scale, rel=1e-15)
    assert u[1] == pytest.approx(0.5 * e.steering_scale + e.steering_bias, rel=1e-15)
    # the bias is drawn in rad/s (the third standard normal of the landing's constants) and applied as a fraction
    # of the 2 rad/s pitch-rate bound
    z = np.random.default_rng(landing_streams(landing_seed(4))[0]).standard_normal(6)
    assert e.steering_bias == pytest.approx(0.01 * z[2] / 2.0, rel=1e-15)
    assert e.thrust_scale == pytest.approx(1.0 + 0.03 * z[0], rel=1e-15)
    quad_mass = _plant(QUAD_QC, DispersionSet(mass_sigma=0.05), seed=4)
    assert quad_mass.applied(np.array([0.5, 0.0]))[0] == pytest.approx(0.5 / quad_mass.errors.mass_ratio)


def test_levels_scale_every_dispersion():
    default = DEFAULT_SETS['tvr']
    double = default.scaled(2.0)
    assert double.state_latency_s == 2 * default.state_latency_s
    assert double.navigation_sigma['omega'] == 2 * default.navigation_sigma['omega']
    assert double.isp_sigma == 2 * default.isp_sigma
    assert default.scaled(0.0).is_zero and not default.is_zero
    with pytest.raises(DispersionError):
        default.scaled(-1.0)


def test_every_default_set_fits_its_problems():
    for name in ('quad-qc', 'quad-toc', 'ssc-qc', 'ssc-moc', 'rwsc-qc', 'rwsc-moc', 'tvr-qc', 'tvr-moc'):
        problem = get_problem(name)
        assert resolve_dispersions('default', problem=problem).checked_for(problem.model) is not None
        assert resolve_dispersions('none', problem=problem).is_zero


def test_a_yaml_file_reads_back_and_bad_files_get_clear_errors(tmp_path):
    good = tmp_path / 'mine.yaml'
    good.write_text('navigation_sigma: {x: 1.5, vz: 0.1}\nstate_latency_s: 0.05\nthrust_scale_sigma: 0.03\n')
    dispersions = read_dispersions(good, problem=SSC_MOC)
    assert dispersions.navigation_sigma == {'x': 1.5, 'vz': 0.1}
    assert (dispersions.state_latency_s, dispersions.thrust_scale_sigma, dispersions.mass_sigma) == (0.05, 0.03, 0.0)
    assert resolve_dispersions(str(good), problem=SSC_MOC) == dispersions
    cases = {
        'unknown.yaml': ('thrust_sigma: 0.03\n', 'unknown key'),
        'malformed.yaml': ('navigation_sigma: {x: 1\n', 'not valid YAML'),
        'list.yaml': ('- 1\n- 2\n', 'mapping'),
        'state.yaml': ('navigation_sigma: {theta: 0.1}\n', 'not a state of ssc'),
        'negative.yaml': ('mass_sigma: -0.01\n', '>= 0'),
        'text.yaml': ('mass_sigma: lots\n', '>= 0'),
    }
    for file_name, (text, message) in cases.items():
        path = tmp_path / file_name
        path.write_text(text)
        with pytest.raises(DispersionError, match=message):
            read_dispersions(path, problem=SSC_MOC)
    isp = tmp_path / 'isp.yaml'
    isp.write_text('isp_sigma: 0.01\n')
    with pytest.raises(DispersionError, match='no propellant'):
        read_dispersions(isp, problem=QUAD_QC)
    with pytest.raises(DispersionError, match='cannot read'):
        read_dispersions(tmp_path / 'missing.yaml', problem=SSC_MOC)


def test_a_dispersed_flight_needs_its_seed():
    with pytest.raises(ValueError, match='dispersion_seed'):
        fly(problem=QUAD_QC, policy=lambda x: np.zeros(2), initial_state=QUAD_QC.default_initial_state,
            dispersions=DispersionSet())
    with pytest.raises(DispersionError):
        landing_seed(-1)
    assert landing_seed(3, 2).entropy == [3, 2]


def test_a_seed_sequence_gives_the_same_landing_however_often_it_is_used():
    seed = landing_seed(6, 2)
    first = _plant_from(seed)
    assert _plant_from(seed).errors == first.errors
    assert np.array_equal(_plant_from(seed).observation(), _plant_from(seed).observation())


def _plant_from(seed):
    return DispersedPlant(problem=SSC_MOC, dispersions=default_dispersions(SSC_MOC), seed=seed,
                          initial_state=SSC_MOC.default_initial_state, control_rate_hz=RATE_HZ, physics_dt_s=0.001)


def test_a_delay_of_a_fraction_of_a_period_splits_the_period_between_two_commands():
    """D = 1.5 periods at 100 Hz: over period k the actuators apply command k-2 for its first half and command k-1
    for its second (the reference: the nominal propagator over each half, the same RK4 arithmetic, to 1e-12); the
    period's recorded applied control is their mean."""
    plant = _plant(SSC_MOC, DispersionSet(control_delay_s=0.015))
    assert (plant.delay_ticks, plant.delay_fraction) == (1, pytest.approx(0.5, abs=1e-12))
    half = Propagator(model=SSC_MOC.model, duration=0.005, physics_dt=0.001)
    hold = SSC_MOC.model.clip_control(np.zeros(2))
    commands = [np.array([0.3 + 0.2 * k, 0.05 * k]) for k in range(4)]
    due = [hold, hold] + commands  # what acts from the start of period k on: command k-2 (hold before)
    x = plant.state
    for k, command in enumerate(commands):
        x = half(half(x, due[k]), due[k + 1])
        np.testing.assert_allclose(plant.advance(command), x, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(plant.last_applied, 0.5 * (due[k] + due[k + 1]), rtol=0, atol=1e-15)


def test_a_latency_of_a_fraction_of_a_period_shows_the_state_between_two_ticks():
    plant = _plant(SSC_MOC, DispersionSet(state_latency_s=0.025))  # 2.5 periods
    assert (plant.latency_ticks, plant.latency_fraction) == (2, pytest.approx(0.5, abs=1e-12))
    states = [plant.state]
    for k in range(6):
        seen = plant.observation()
        before, after = states[max(0, k - 3)], states[max(0, k - 2)]
        np.testing.assert_allclose(seen, 0.5 * before + 0.5 * after, rtol=1e-14, atol=1e-9)
        states.append(plant.advance(np.array([0.9, 0.01 * k])))
    assert not np.allclose(states[3], states[2])  # the states do move: the interpolation is tested


def test_a_half_period_delay_changes_the_quad_flight_and_its_level_zero_does_not():
    """The QUAD default set at ×0.5: 5 ms of latency and delay at 100 Hz, half a control period, which used to
    round to none. Now they change the flight (the controls differ from the undispersed ones by more than 1e-6),
    and the same set at ×0 is the undispersed flight bit for bit."""
    policy = load_policy(default_model_dir('quad-qc'))
    x0 = QUAD_QC.default_initial_state
    plain = fly(problem=QUAD_QC, policy=policy, initial_state=x0)
    timing = DispersionSet(state_latency_s=QUAD_QC_HALF, control_delay_s=QUAD_QC_HALF)
    assert default_dispersions(QUAD_QC).scaled(0.5).control_delay_s == pytest.approx(QUAD_QC_HALF, rel=1e-12)
    delayed = fly(problem=QUAD_QC, policy=policy, initial_state=x0, dispersions=timing,
                  dispersion_seed=landing_seed(1))
    steps = min(len(plain.controls), len(delayed.controls))
    assert np.max(np.abs(plain.controls[:steps] - delayed.controls[:steps])) > 1e-6
    assert np.max(np.abs(plain.states[1:steps] - delayed.states[1:steps])) > 1e-6
    zero = fly(problem=QUAD_QC, policy=policy, initial_state=x0, dispersions=timing.scaled(0.0),
               dispersion_seed=landing_seed(1))
    assert np.array_equal(zero.states, plain.states) and np.array_equal(zero.controls, plain.controls)


QUAD_QC_HALF = 0.005  # [s], half of the 100 Hz control period
