"""The main job: `lander run` lands with the shipped model through the nodes over DDS, and its evaluation
from the MCAP equals the offline evaluation of the same initial state (same stepping, same metrics)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.nodes.supervisor import reserve_domain_id
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem
from ros_helpers import ros_env

PROBLEM = get_problem('quad-qc')


def test_lander_run_lands_and_matches_the_offline_evaluation(tmp_path):
    x0 = PROBLEM.default_initial_state
    with reserve_domain_id(None) as domain:
        result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'run', '--problem', 'quad-qc',
                                 '--out', str(tmp_path)], env=ros_env(domain), capture_output=True, text=True,
                                timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'SUCCESS' in result.stdout
    recorded = json.loads((tmp_path / 'evaluation.json').read_text())
    assert (tmp_path / 'landing.png').stat().st_size > 10_000
    assert (tmp_path / 'landing.mcap').stat().st_size > 0
    assert recorded['success'] is True and isinstance(recorded['optimality_error'], float)
    assert 'outside the envelope' not in (tmp_path / 'dnn_node.log').read_text()  # a nominal flight

    solver = IndirectSolver(problem=PROBLEM)
    optimal = solver.solve(initial_state=x0)
    run = fly(problem=PROBLEM, policy=load_policy(default_model_dir('quad-qc')), initial_state=x0)
    offline = evaluate_landing(problem=PROBLEM, times=run.times, states=run.states, controls=run.controls,
                               optimal=optimal, optimal_dense=solver.shooting.dense_trajectory(optimal))
    online = recorded['evaluation']
    assert online['success'] == offline.success
    for key in ('distance_r', 'distance_v', 'distance_theta', 'distance_tolerance_units'):
        assert online[key] == pytest.approx(getattr(offline, key), abs=1e-3)
    assert online['optimality_error'] == pytest.approx(offline.optimality_error, abs=1e-6)
    assert recorded['end_reason'] == run.end_reason


def test_the_recording_reads_with_two_independent_readers(tmp_path):
    """The MCAP written by the recorder node during `lander run` decodes with mcap-ros2-support and rosbags
    (the start, x < 0, given the plain way: `--x0 -2,...`)."""
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    with reserve_domain_id(None) as domain:
        result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'run', '--problem', 'quad-qc',
                                 '--x0', '-2,6,0.2,-0.4,-0.1', '--out', str(tmp_path)], env=ros_env(domain),
                                capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    path = tmp_path / 'landing.mcap'
    counts = {}
    for item in read_ros2_messages(str(path)):
        counts[item.channel.topic] = counts.get(item.channel.topic, 0) + 1
    assert counts['/lander/state'] > 100 and counts['/lander/control'] >= counts['/lander/state'] - 1
    assert counts['/lander/episode'] == 1
    # publish_clock: false is set by config/quad_qc.yaml alone (sim_node's default is true): the file was read
    assert '/clock' not in counts
    with AnyReader([path]) as reader:
        states = [reader.deserialize(raw, conn.msgtype) for conn, _, raw in reader.messages()
                  if conn.topic == '/lander/state']
    assert len(states) == counts['/lander/state']
    assert list(states[0].name) == ['x', 'z', 'vx', 'vz', 'theta']
    np.testing.assert_allclose(states[0].position, [-2, 6, 0.2, -0.4, -0.1])


def test_lander_run_refuses_a_malformed_state(tmp_path):
    result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'run', '--problem', 'quad-qc',
                             '--x0', '1,2,three', '--out', str(tmp_path)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2 and 'comma-separated' in result.stderr


@pytest.mark.parametrize('law, n', [('dnn', 3), ('mpc', 2)])
def test_a_campaign_flies_every_landing_through_the_same_nodes_and_matches_offline(tmp_path, law, n):
    """`lander campaign`: one start of the three nodes for n landings; the recording cut into landings
    (each from its own initial state, times from 0) evaluates exactly as the offline flights of the same states
    (same stepping: the same successes, optimality within 1e-6). With `--law mpc` the guidance node keeps a plan:
    it must start a fresh one for each landing (at each /lander/episode), as the offline flights do; one
    hand-over shows it (the MPC landing costs a re-plan a period)."""
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.nodes.run_record import read_run, split_landings

    with reserve_domain_id(None) as domain:
        result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'campaign', '--problem', 'quad-qc',
                                 '--n', str(n), '--seed', '4', '--workers', '1', '--law', law, '--out', str(tmp_path)],
                                env=ros_env(domain), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((tmp_path / 'campaign.json').read_text())
    assert summary['success_disagreements'] == [] and summary['ros']['n'] == n and summary['law'] == law
    assert abs(summary['optimality_error_difference']) < 1e-6
    assert summary['throughput']['ticks'] > 100 * n and summary['throughput']['ticks_per_s'] > 0
    assert (tmp_path / 'sim_node.log').read_text().count('landing ') == n - 1  # the hand-overs, one process
    landings = split_landings(read_run(tmp_path / 'landing.mcap'))
    starts = draw_initial_states(problem_name='quad-qc', n=n, seed=4)
    assert [landing.episode['episode'] for landing in landings] == list(range(n))
    for landing, x0 in zip(landings, starts):
        np.testing.assert_allclose(landing.states[0], x0, atol=1e-12)
        assert landing.state_times[0] == pytest.approx(0.0, abs=1e-9)


def test_a_campaign_flies_the_dnn_law_with_its_options_as_the_offline_flights_do(tmp_path):
    """`lander campaign --dispersions default --compensate-delay`: the guidance node is given the set's latency
    plus delay (QUAD: 10 + 10 ms) as its `compensated_delay_s`, the offline twins the same setting of
    `make_policy`, so the two agree landing by landing as without it (same successes, optimality within 1e-6);
    a DNN option on another law (the delay compensation is any law's), or a margin on the QUAD, is refused before
    any node starts."""
    with reserve_domain_id(None) as domain:
        result = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'campaign', '--problem', 'quad-qc',
                                 '--n', '2', '--seed', '4', '--workers', '1', '--dispersions', 'default',
                                 '--compensate-delay', '--out', str(tmp_path)],
                                env=ros_env(domain), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((tmp_path / 'campaign.json').read_text())
    assert summary['dnn_options'] == {'compensated_delay_s': pytest.approx(0.02, abs=1e-12)}
    assert 'state predicted 0.02 s ahead' in (tmp_path / 'dnn_node.log').read_text()
    assert summary['success_disagreements'] == [] and summary['ros']['n'] == 2
    assert abs(summary['optimality_error_difference']) < 1e-6
    for extra, message in ((['--filter-navigation', '--law', 'zem-zev'], 'is a setting of the dnn law, not of zem-zev'),
                           (['--thrust-margin', '0.03'], 'no mass state')):
        refused = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'campaign', '--problem', 'quad-qc',
                                  '--n', '1', '--dispersions', 'default', *extra, '--out', str(tmp_path / 'no')],
                                 capture_output=True, text=True, timeout=120)
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
        assert not (tmp_path / 'no' / 'sim_node.log').exists()
