"""The package builds with colcon, and its executables are found and start the way `ros2 run` does it:
ament_index_python.get_package_prefix(PKG) + lib/PKG/EXE."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ros_helpers import ROOT, ros_env

VENV_BIN = Path(sys.executable).parent
STARTUP_WAIT_S = 60.0  # [s] for a node to log that it is built (a slow, loaded machine takes seconds)


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    base = tmp_path_factory.mktemp('colcon')
    colcon = VENV_BIN / 'colcon'
    result = subprocess.run(
        [str(colcon), '--log-base', str(base / 'log'), 'build', '--base-paths', str(ROOT),
         '--build-base', str(base / 'build'), '--install-base', str(base / 'install')],
        cwd=base, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return base / 'install'


def _env(install: Path, domain_id: int) -> dict:
    env = ros_env(domain_id)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(install / 'lander_guidance'), str(Path(sys.prefix))])
    env.pop('PYTHONPATH', None)
    # the installed package, not the source tree, must be the one imported
    site = next((install / 'lander_guidance' / 'lib').glob('python3*/site-packages'))
    env['PYTHONPATH'] = str(site)
    return env


def _ros2_run_path(install: Path, executable: str, env: dict) -> Path:
    code = ('from ament_index_python.packages import get_package_prefix; '
            "print(get_package_prefix('lander_guidance'))")
    prefix = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True,
                            cwd='/').stdout.strip()
    assert Path(prefix) == install / 'lander_guidance'
    return Path(prefix) / 'lib' / 'lander_guidance' / executable


def test_shipped_model_and_index_entry_are_installed(install):
    share = install / 'lander_guidance' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'lander_guidance').is_file()
    assert (share / 'lander_guidance' / 'package.xml').is_file()
    assert (share / 'lander_guidance' / 'models' / 'quad_qc' / 'model.json').is_file()


def test_parameter_and_launch_files_are_installed_in_the_share_directory(install):
    share = install / 'lander_guidance' / 'share' / 'lander_guidance'
    for folder, pattern in (('config', '*.yaml'), ('config/flight', '*.yaml'), ('launch', '*.launch.py')):
        sources = sorted(p.name for p in (ROOT / folder).glob(pattern))
        assert sources, folder
        assert sorted(p.name for p in (share / folder).glob(pattern)) == sources
        for name in sources:
            assert (share / folder / name).read_bytes() == (ROOT / folder / name).read_bytes()


def _start_and_stop(command: list[str], *, env: dict, cwd) -> tuple[bool, int, str]:
    """Start a node, wait for its first log line (at most STARTUP_WAIT_S), let it spin 1 s, SIGINT it: (alive
    until then, exit status, output)."""
    process = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(process.stdout.readline, '')), daemon=True)
    reader.start()
    started = time.monotonic()  # every node logs one line when it is built: wait for it, not a fixed time
    while not lines and process.poll() is None and time.monotonic() - started < STARTUP_WAIT_S:
        time.sleep(0.1)
    time.sleep(1.0)  # then spin a moment
    alive = process.poll() is None
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    reader.join(timeout=5)
    return alive, process.returncode, ''.join(lines)


def test_the_guidance_node_takes_the_flight_options_file_after_the_problems_own(install, tmp_path):
    """`ros2 run lander_guidance dnn_node --ros-args --params-file <share>/config/quad_toc.yaml --params-file
    <share>/config/flight/quad_toc.yaml`: the installed flight file is read by rcl on top of the problem's file, and
    the node flies every QUAD-TOC correction (its start-up line names each)."""
    from lander_guidance.nodes.supervisor import reserve_domain_id

    config = install / 'lander_guidance' / 'share' / 'lander_guidance' / 'config'
    with reserve_domain_id(None) as domain:
        env = _env(install, domain)
        command = [str(_ros2_run_path(install, 'dnn_node', env)), '--ros-args', '--params-file',
                   str(config / 'quad_toc.yaml'), '--params-file', str(config / 'flight' / 'quad_toc.yaml')]
        alive, returncode, output = _start_and_stop(command, env=env, cwd=tmp_path)
    assert alive and returncode in (0, -signal.SIGINT, 130), output
    for part in ('(quad-toc)', 'state predicted 0.02 s ahead', "navigation filtered for 'quad default'",
                 'terminal regulator within 3 tolerance units', "thrust estimated for 'quad default'"):
        assert part in output, output


@pytest.mark.parametrize('executable, parameters', [
    ('dnn_node', []),
    ('zem_zev_node', []),
    ('mpc_node', []),
    ('convex_node', ['-p', 'problem:=ssc-moc']),  # lossless convexification is SSC-MOC's
    ('sim_node', ['-p', 'startup_timeout_s:=30.0']),
    ('recorder_node', ['-p', 'output:={tmp}/run.mcap']),
    ('link_node', []),  # no file of its own: the relay is set with -p (docs/links.md)
])
def test_executables_are_found_and_start(install, tmp_path, executable, parameters):
    """As `ros2 run lander_guidance EXE --ros-args --params-file <share>/config/quad_qc.yaml -p ...` would."""
    from lander_guidance.nodes.supervisor import reserve_domain_id

    parameter_file = install / 'lander_guidance' / 'share' / 'lander_guidance' / 'config' / 'quad_qc.yaml'
    with reserve_domain_id(None) as domain:
        env = _env(install, domain)
        path = _ros2_run_path(install, executable, env)
        assert path.is_file() and os.access(path, os.X_OK)
        command = [str(path), '--ros-args', '--params-file', str(parameter_file),
                   *[p.format(tmp=tmp_path) for p in parameters]]
        alive, returncode, output = _start_and_stop(command, env=env, cwd=tmp_path)
        assert alive, f'{executable} exited early:\n{output}'
        assert returncode in (0, -signal.SIGINT, 130), output
        if executable == 'dnn_node':  # it loaded the shipped model from the install's share directory
            assert 'Traceback' not in output
        if executable in ('zem_zev_node', 'mpc_node', 'convex_node'):
            law = executable[:-len('_node')].replace('_', '-')  # a baseline's executable flies its law by default
            assert f'law {law}, model none' in output and 'Traceback' not in output, output
