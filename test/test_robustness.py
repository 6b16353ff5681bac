"""`lander robustness`: the laws side by side at every dispersion level, as JSON, records and a PNG; clear errors
for an unknown law, a law outside its problem and a malformed dispersion file."""
import json
import subprocess
import sys

import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.baselines.laws import parse_laws
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem


def _lander(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'lander_guidance.cli', *args], capture_output=True, text=True,
                          timeout=timeout)


def test_robustness_writes_every_law_at_every_level_and_its_nominal_row_is_the_plain_flight(tmp_path):
    result = _lander('robustness', '--problem', 'quad-qc', '--n', '1', '--seed', '3', '--dispersions', 'default',
                     '--laws', 'dnn,zem-zev', '--workers', '1', '--out', str(tmp_path), '--json')
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    assert printed == json.loads((tmp_path / 'robustness.json').read_text())
    assert printed['problem'] == 'quad-qc' and printed['dispersions']['name'] == 'quad default'
    assert set(printed['laws']) == {'dnn', 'zem-zev'}
    for figures in printed['laws'].values():
        assert set(figures['by_level']) == {'0', '0.5', '1', '2'}
        for key in ('success_rate', 'optimality_error', 'step_time_us'):
            assert key in figures
        assert figures['step_time_us'] > 0.0
    assert (tmp_path / 'robustness.png').stat().st_size > 10_000
    records = [json.loads(line) for line in (tmp_path / 'records.jsonl').read_text().splitlines()]
    assert len(records) == 2 * 4  # two laws, four levels

    # level 0 is the undispersed flight: the same success and cost excess as fly and evaluate_landing give
    problem = get_problem('quad-qc')
    x0 = draw_initial_states(problem_name='quad-qc', n=1, seed=3)[0]
    solver = IndirectSolver(problem=problem)
    optimal = solver.solve(initial_state=x0)
    run = fly(problem=problem, policy=load_policy(default_model_dir('quad-qc')), initial_state=x0)
    plain = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.controls,
                             optimal=optimal, optimal_dense=solver.dense_trajectory(optimal))
    nominal = printed['laws']['dnn']['by_level']['0']
    assert nominal['success_rate'] == float(plain.success)
    assert nominal['optimality_error'] == pytest.approx(plain.optimality_error, rel=1e-9)


@pytest.mark.parametrize('arguments, message', [
    (('--laws', 'dnn,pid'), 'unknown guidance law(s) pid'),
    (('--laws', 'convex'), 'convex law is for ssc-moc only'),
    (('--dispersions', 'DISPERSION_FILE'), 'unknown key(s) thrust_sigma'),
    (('--thrust-margin', '0.03'), 'not quad (no mass state)'),
    (('--thrust-margin', '0.6'), 'thrust margin must be a fraction in [0, 0.5)'),
    (('--margin-rule', 'final-burn'), '--margin-rule final-burn needs a --thrust-margin > 0'),
    (('--margin-rule', 'latched'), "invalid choice: 'latched'"),
    (('--laws', 'zem-zev', '--compensate-delay'), '--compensate-delay is a setting of the dnn law'),
    (('--dispersions', 'HALF_PERIOD_FILE', '--compensate-delay'), 'only whole periods are compensated'),
    (('--laws', 'zem-zev', '--dispersions', 'HALF_PERIOD_FILE', '--compensate-baselines'),
     'only whole periods are compensated'),
    (('--filter-navigation',), 'needs a navigation_sigma > 0'),  # --dispersions none: nothing to filter
    (('--laws', 'zem-zev', '--dispersions', 'default', '--filter-navigation'),
     '--filter-navigation is a setting of the dnn law'),
    (('--estimate-thrust',), 'needs a thrust_scale_sigma or mass_sigma > 0'),  # --dispersions none
    (('--dispersions', 'HALF_PERIOD_THRUST_FILE', '--estimate-thrust'), 'only whole periods are compensated'),
])
def test_robustness_refuses_bad_input_clearly(tmp_path, arguments, message):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('thrust_sigma: 0.03\n')
    half = tmp_path / 'half.yaml'
    half.write_text('state_latency_s: 0.015\n')  # 1.5 control periods at 100 Hz
    half_thrust = tmp_path / 'half_thrust.yaml'
    half_thrust.write_text('state_latency_s: 0.015\nthrust_scale_sigma: 0.02\n')  # the estimate cannot pair it
    files = {'DISPERSION_FILE': str(bad), 'HALF_PERIOD_FILE': str(half), 'HALF_PERIOD_THRUST_FILE': str(half_thrust)}
    arguments = tuple(files.get(a, a) for a in arguments)
    result = _lander('robustness', '--problem', 'quad-qc', '--n', '1', '--out', str(tmp_path), *arguments)
    assert result.returncode == 2
    assert message in result.stderr and 'Traceback' not in result.stderr


def test_laws_parse_in_order_and_twice_is_refused():
    assert parse_laws('zem-zev, dnn', problem='ssc-moc') == ('zem-zev', 'dnn')
    with pytest.raises(ValueError, match='twice'):
        parse_laws('dnn,dnn', problem='ssc-moc')


def test_a_campaign_judges_a_dispersed_landing_on_its_true_states_replayed_from_its_controls():
    from lander_guidance.commands.campaign import true_flight
    from lander_sim.dispersions import default_dispersions, landing_seed

    problem = get_problem('quad-qc')
    dispersions, seed = default_dispersions(problem), landing_seed(5, 1)
    x0 = problem.default_initial_state
    run = fly(problem=problem, policy=load_policy(default_model_dir('quad-qc')), initial_state=x0,
              dispersions=dispersions, dispersion_seed=seed)
    shown = np.vstack((run.observations, run.states[-1:]))  # what the recording holds
    episode = {'state': run.states[-1].tolist(), 'control_rate_hz': 100.0, 'episode': 1}
    times, states, applied, reason = true_flight(problem=problem, dispersions=dispersions, seed=seed, initial_state=x0,
                                                 recorded=(run.times, shown, run.controls, run.end_reason),
                                                 episode=episode)
    np.testing.assert_array_equal(states, run.states)
    np.testing.assert_array_equal(applied, run.applied_controls)
    episode['state'] = (run.states[-1] + 1e-3).tolist()
    with pytest.raises(ValueError, match='replayed true flight'):
        true_flight(problem=problem, dispersions=dispersions, seed=seed, initial_state=x0,
                    recorded=(run.times, shown, run.controls, run.end_reason), episode=episode)


TIMINGS = ('step_time_us', 'step_time_max_us', 'guidance_per_landing_s', 'step_time_median_s', 'step_time_max_s',
           'guidance_s', 'flight_s')  # wall-clock figures: they differ from run to run


def _without_timings(value):
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k not in TIMINGS}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def test_robustness_on_a_dask_cluster_gives_the_json_of_the_local_run(tmp_path):
    """`--scheduler` against a real Dask cluster started here (a scheduler and one single-thread worker in this
    process, over TCP on localhost), beside `--workers 1`: the same JSON and the same records, the wall-clock
    figures left out; the cluster ran the tasks (its scheduler has seen fly_state tasks)."""
    from distributed import Client, LocalCluster

    arguments = ('robustness', '--problem', 'quad-qc', '--n', '2', '--seed', '4', '--dispersions', 'default',
                 '--laws', 'dnn,zem-zev', '--json')
    local = _lander(*arguments, '--workers', '1', '--out', str(tmp_path / 'local'))
    assert local.returncode == 0, local.stderr
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol='tcp', host='127.0.0.1',
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = _lander(*arguments, '--scheduler', cluster.scheduler_address, '--out', str(tmp_path / 'dask'))
        assert dask.returncode == 0, dask.stderr
        ran = client.run_on_scheduler(lambda dask_scheduler: [name for name in dask_scheduler.task_prefixes])
    assert 'fly_state' in ran
    assert _without_timings(json.loads(dask.stdout)) == _without_timings(json.loads(local.stdout))
    records = {name: [_without_timings(json.loads(line))
                      for line in (tmp_path / name / 'records.jsonl').read_text().splitlines()]
               for name in ('local', 'dask')}
    assert len(records['local']) == 2 * 2 * 4 and records['dask'] == records['local']


def test_compensated_baselines_fly_as_make_policy_compensates_them():
    """``fly_state(compensate_baselines=True)``: ZEM/ZEV at ×1 of the QUAD default set is the landing of
    ``make_policy(compensated_delay_s=L + D)`` under the same draw (cost to 1e-12 relative), and differs from the
    uncompensated one; the DNN's own compensation is left off."""
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.robustness import fly_state
    from lander_sim.dispersions import default_dispersions, landing_seed

    problem = get_problem('quad-qc')
    dispersions = default_dispersions(problem)
    x0 = draw_initial_states(problem_name='quad-qc', n=1, seed=3)[0]
    records = {flag: fly_state(problem_name='quad-qc', model_dir=str(default_model_dir('quad-qc')), initial_state=x0,
                               index=0, seed=3, dispersions=dispersions, levels=(1.0,), laws=('zem-zev',),
                               compensate_baselines=flag)[0]
               for flag in (False, True)}
    policy = make_policy(law='zem-zev', problem=problem, dnn=None, optimal=None, control_rate_hz=100.0,
                         compensated_delay_s=dispersions.state_latency_s + dispersions.control_delay_s)
    run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
              dispersion_seed=landing_seed(3, 0))
    flown = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.applied_controls)
    assert records[True]['cost'] == pytest.approx(flown.cost, rel=1e-12)
    assert records[False]['cost'] != pytest.approx(flown.cost, rel=1e-6)
