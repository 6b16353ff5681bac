"""The DNN's flight options (lander_guidance.learning.flight_options): one entry per problem, each a valid set of
the DNN law's options for the problem's default dispersion set; ``--flight-options`` on the command line gives exactly
those options, the campaign's node parameters are the flight file's (config/flight, test_ros_files), and giving an
option by hand beside it, or it with a baseline, is a clear error; the mass-optimal landers' options land a traced
dispersed final burn that stops below the target."""
import argparse

import numpy as np
import pytest

from lander_guidance.commands import campaign, robustness
from lander_guidance.learning.flight_options import FLIGHT_OPTIONS, FlightOptions, flight_options
from lander_sim.dispersions import default_dispersions
from lander_sim.problems import PROBLEMS, get_problem


def _parse(module, *arguments: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.register(parser.add_subparsers())
    return parser.parse_args([module.__name__.rsplit('.', 1)[1], *arguments])


def test_every_problem_has_flight_options_and_an_unknown_one_is_a_clear_error():
    assert set(FLIGHT_OPTIONS) == set(PROBLEMS)
    assert flight_options('ssc-qc') == FlightOptions()  # the bare network holds there
    with pytest.raises(ValueError, match='unknown problem'):
        flight_options('lunar-hopper')


@pytest.mark.parametrize('problem', list(PROBLEMS))
def test_flight_options_are_exactly_the_options_given_and_valid_for_the_default_set(problem):
    """`lander robustness --flight-options` sets the problem's options and no other; they pass the DNN law's checks
    for the default set at every level (whole delay periods, a set the filter and the estimate can be designed for,
    a margin the model can fly)."""
    args = _parse(robustness, '--problem', problem, '--flight-options')
    model = get_problem(problem)
    robustness.check_dnn_options(args=args, problem=model, dispersions=default_dispersions(model),
                                 levels=(0.0, 0.5, 1.0, 2.0), flown_instead=None)
    options = flight_options(problem)
    assert args.compensate_delay == options.compensate_delay
    assert args.filter_navigation == options.filter_navigation
    assert args.estimate_thrust == options.estimate_thrust
    assert args.terminal_radius == options.terminal_radius_tu
    assert args.terminal_reach == options.terminal_reach_s
    assert args.thrust_margin == options.thrust_margin and args.margin_rule == options.margin_rule


@pytest.mark.parametrize('problem', ['quad-toc', 'tvr-qc', 'tvr-moc', 'ssc-moc', 'rwsc-qc'])
def test_a_campaign_with_flight_options_gives_the_guidance_node_the_flight_files_parameters(problem):
    """``lander campaign --dispersions default --flight-options``: the parameters the guidance node is started with
    are the options that are on in config/flight/<problem>.yaml (``FlightOptions.node_parameters``)."""
    args = _parse(campaign, '--problem', problem, '--dispersions', 'default', '--flight-options')
    model = get_problem(problem)
    _, parameters = campaign.dnn_law_settings(args=args, problem=model, dispersions=default_dispersions(model),
                                              spec='default')
    off = FlightOptions().node_parameters(problem=model)
    on = {key: value for key, value in flight_options(problem).node_parameters(problem=model).items()
          if value != off[key]}
    assert parameters == pytest.approx(on) if on else parameters == {}


def test_an_option_by_hand_beside_flight_options_or_flight_options_on_a_baseline_is_refused():
    model = get_problem('quad-toc')
    args = _parse(robustness, '--problem', 'quad-toc', '--flight-options', '--terminal-radius', '2')
    with pytest.raises(ValueError, match='--flight-options sets the DNN.s options itself.*--terminal-radius'):
        robustness.check_dnn_options(args=args, problem=model, dispersions=default_dispersions(model),
                                     levels=(1.0,), flown_instead=None)
    args = _parse(campaign, '--problem', 'quad-toc', '--flight-options', '--law', 'zem-zev')
    with pytest.raises(ValueError, match='--flight-options is a setting of the dnn law, not of zem-zev'):
        campaign.dnn_law_settings(args=args, problem=model, dispersions=default_dispersions(model), spec='default')


def test_a_terminal_reach_without_a_terminal_radius_is_refused_on_every_command():
    """The reach extends the regulator's radius (``learning.terminal``): alone it is a clear error."""
    from lander_guidance.commands import evaluate
    from lander_guidance.commands.common import terminal_options

    model = get_problem('tvr-qc')
    args = _parse(robustness, '--problem', 'tvr-qc', '--terminal-reach', '15')
    with pytest.raises(ValueError, match='--terminal-reach needs a --terminal-radius'):
        robustness.check_dnn_options(args=args, problem=model, dispersions=default_dispersions(model),
                                     levels=(1.0,), flown_instead=None)
    with pytest.raises(ValueError, match='--terminal-reach needs a --terminal-radius'):
        terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-reach', '15'))
    assert terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-radius', '3',
                                   '--terminal-reach', '15')) == {'terminal_radius_tu': 3.0, 'terminal_reach_s': 15.0}
    assert terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-radius', '3')) == {
        'terminal_radius_tu': 3.0}
    assert terminal_options(_parse(evaluate, '--problem', 'tvr-qc')) is None


def test_a_terminal_reach_pace_without_a_reach_is_refused_and_with_one_reaches_the_dnn_law():
    """The reach pace sets the reach's regulator (``learning.terminal``): without a reach it is a clear error on every
    command; with one it is passed on as ``terminal_reach_pace_s``, and left out when 0."""
    from lander_guidance.commands import evaluate
    from lander_guidance.commands.common import terminal_options

    model = get_problem('tvr-qc')
    args = _parse(robustness, '--problem', 'tvr-qc', '--terminal-radius', '3', '--terminal-reach-pace', '1')
    with pytest.raises(ValueError, match='--terminal-reach-pace needs a --terminal-reach'):
        robustness.check_dnn_options(args=args, problem=model, dispersions=default_dispersions(model),
                                     levels=(1.0,), flown_instead=None)
    with pytest.raises(ValueError, match='--terminal-reach-pace needs a --terminal-reach'):
        terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-radius', '3',
                                '--terminal-reach-pace', '1'))
    assert terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-radius', '3', '--terminal-reach',
                                   '15', '--terminal-reach-pace', '1')) == {
        'terminal_radius_tu': 3.0, 'terminal_reach_s': 15.0, 'terminal_reach_pace_s': 1.0}
    assert 'terminal_reach_pace_s' not in terminal_options(_parse(evaluate, '--problem', 'tvr-qc', '--terminal-radius',
                                                                  '3', '--terminal-reach', '15'))


def test_the_mass_optimal_landers_flight_options_land_a_final_burn_that_stops_below_the_target():
    """SSC-MOC, ``lander robustness --seed 1 --flight-options`` landing 12 at ×2 (k = 0.991, a −0.13° steering
    bias): the final burn stops 15 m below the target (measured: 15.2 m). With the margin and the estimate alone
    the network climbs away (measured: 225 m up, out at the time limit); with the regulator and its reach added (the
    shipped options) it lands (measured: at 49.6 s) without rising again above the target (measured: 5.1 m below at
    most)."""
    from dataclasses import replace

    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import landing_seed

    problem = get_problem('ssc-moc')
    options = flight_options('ssc-moc')
    assert options.terminal_radius_tu == 3.0 and options.terminal_reach_s == 15.0
    dnn = load_policy(default_model_dir(problem.name))
    dispersions = default_dispersions(problem).scaled(2.0)
    x0 = draw_initial_states(problem_name=problem.name, n=13, seed=1)[12]
    altitude, climb = problem.model.altitude_index, problem.model.state_names.index('vz')

    def landing(flown: FlightOptions):
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                             thrust_margin=flown.thrust_margin, thrust_margin_rule=flown.margin_rule,
                             terminal_radius_tu=flown.terminal_radius_tu, terminal_reach_s=flown.terminal_reach_s,
                             thrust_estimate=dispersions if flown.estimate_thrust else None,
                             thrust_estimate_delay_s=dispersions.state_latency_s + dispersions.control_delay_s)
        run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
                  dispersion_seed=landing_seed(1, 12))
        z = run.states[:, altitude]
        lowest = int(np.argmax((run.states[:, climb] > 0.0) & (z < 30.0)))  # where the final burn stops
        return run, z[lowest], np.max(z[lowest:])

    run, stopped, highest = landing(replace(options, terminal_radius_tu=0.0, terminal_reach_s=0.0))
    assert run.end_reason == 'time limit' and stopped < -10.0 and highest > 100.0
    run, stopped, highest = landing(options)
    assert run.end_reason == 'target' and stopped < -10.0 and highest < 0.0
