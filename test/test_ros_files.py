"""The ROS 2 files: config/<problem>.yaml sets parameters that the nodes declare, with the declared types, under
the names the nodes give themselves; launch/landing.launch.py names the installed executables and parameter
files that exist. Both read as text (ast, yaml): `launch` is not installed here and is never imported."""
import ast
import re
from pathlib import Path

import pytest
import yaml

from lander_guidance.nodes.supervisor import node_command
from lander_guidance.share import params_file
from lander_sim.problems import PROBLEMS

ROOT = Path(__file__).resolve().parents[1]
NODES = ('sim_node', 'dnn_node', 'recorder_node')
LAUNCH_FILE = ROOT / 'launch' / 'landing.launch.py'
# rcl_interfaces/ParameterType of a YAML value (bool before int: a bool is an int in Python)
_YAML_TYPES = ((bool, 'PARAMETER_BOOL'), (int, 'PARAMETER_INTEGER'), (float, 'PARAMETER_DOUBLE'),
               (str, 'PARAMETER_STRING'))


def _console_scripts() -> dict[str, str]:
    """console_scripts of setup.py: executable -> 'module:function'."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    call = next(node for node in ast.walk(tree)
                if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'setup')
    entry_points = ast.literal_eval(next(k.value for k in call.keywords if k.arg == 'entry_points'))
    return dict(line.replace(' ', '').split('=') for line in entry_points['console_scripts'])


def _declared(executable: str) -> tuple[str, dict[str, str]]:
    """(the node's own name, {parameter: 'PARAMETER_<TYPE>'}) read from the source of its module."""
    module = _console_scripts()[executable].split(':')[0]
    tree = ast.parse((ROOT / (module.replace('.', '/') + '.py')).read_text())
    name, parameters = None, {}
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        if node.func.attr == '__init__' and node.args and isinstance(node.args[0], ast.Constant):
            name = node.args[0].value
        elif node.func.attr == 'declare_parameter':
            kinds = [n.attr for n in ast.walk(node)
                     if isinstance(n, ast.Attribute) and n.attr.startswith('PARAMETER_')]
            assert len(kinds) == 1, ast.dump(node)
            parameters[ast.literal_eval(node.args[0])] = kinds[0]
    return name, parameters


def _yaml_type(value) -> str:
    if isinstance(value, list):
        assert value and len({type(v) for v in value}) == 1, value
        return _yaml_type(value[0]) + '_ARRAY'
    return next(kind for python_type, kind in _YAML_TYPES if isinstance(value, python_type))


def _slug(problem: str) -> str:
    return problem.replace('-', '_')


def test_every_problem_has_a_parameter_file_and_only_they():
    assert sorted(p.name for p in (ROOT / 'config').iterdir() if p.is_file()) == sorted(f'{_slug(p)}.yaml'
                                                                                      for p in PROBLEMS)
    assert sorted(p.name for p in (ROOT / 'config' / 'flight').iterdir()) == sorted(f'{_slug(p)}.yaml'
                                                                                 for p in PROBLEMS)
    for problem in PROBLEMS:
        assert params_file(problem) == ROOT / 'config' / f'{_slug(problem)}.yaml'


@pytest.mark.parametrize('problem', list(PROBLEMS))
def test_parameter_file_sets_declared_parameters_with_their_types(problem):
    content = yaml.safe_load(params_file(problem).read_text())
    assert sorted(content) == sorted(NODES)
    for executable in NODES:
        node_name, declared = _declared(executable)
        assert node_name == executable  # the file's key is the node's name
        assert list(content[executable]) == ['ros__parameters']
        parameters = content[executable]['ros__parameters']
        assert parameters, executable
        for key, value in parameters.items():
            assert key in declared, f'{executable} declares no parameter {key!r}'
            # a DOUBLE written as 100 (an INTEGER in YAML) would be refused by the node at start
            assert _yaml_type(value) == declared[key], (executable, key, value)
    assert content['sim_node']['ros__parameters']['problem'] == problem
    assert content['dnn_node']['ros__parameters']['problem'] == problem


def test_node_command_puts_the_run_values_after_the_parameter_file():
    """rcl applies the assignments in order, the last one winning: -p after the file overrides it."""
    command = node_command('lander_sim.sim_node', {'clock_mode': 'realtime'}, parameter_file=Path('p.yaml'))
    ros_args = command[command.index('--ros-args') + 1:]
    assert ros_args == ['--params-file', 'p.yaml', '-p', 'clock_mode:=realtime']


def _launch_constants() -> dict:
    tree = ast.parse(LAUNCH_FILE.read_text())
    return {target.id: ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
            for target in node.targets if isinstance(target, ast.Name)}


def test_every_node_module_is_a_console_script_named_as_its_node():
    """Each module that starts a ROS node (``rclpy.init`` or ``spinning.run_node`` in a ``main``) is an executable of setup.py, under the
    name that the node gives itself: ``ros2 run lander_guidance <node>`` finds every node."""
    modules = sorted('.'.join(path.relative_to(ROOT).with_suffix('').parts)
                     for folder in ('lander_guidance/nodes', 'lander_sim') for path in (ROOT / folder).glob('*.py')
                     if ('rclpy.init(' in path.read_text() or 'run_node(' in path.read_text())
                     and 'def main(' in path.read_text() and path.name != 'spinning.py')
    assert len(modules) >= 4, modules  # sim, guidance, recorder, link
    # the executable of a module's main (the guidance node's module also starts the baseline laws' executables)
    scripts = {target.split(':')[0]: executable for executable, target in _console_scripts().items()
               if target.endswith(':main')}
    for module in modules:
        assert module in scripts, f'{module} has no console script in setup.py'
        assert _declared(scripts[module])[0] == scripts[module], module


def test_launch_file_names_the_installed_executables():
    constants = _launch_constants()
    assert constants['PACKAGE'] == 'lander_guidance'
    assert set(constants['EXECUTABLES']) == set(NODES) and set(NODES) <= set(_console_scripts())
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, 'id', '') == 'Node']
    assert len(nodes) == 1  # one Node(...) per executable, in a comprehension over EXECUTABLES
    keywords = {k.arg: k.value for k in nodes[0].keywords}
    assert {'package', 'executable', 'name', 'parameters'} <= set(keywords)
    assert isinstance(keywords['executable'], ast.Name) and isinstance(keywords['name'], ast.Name)


def test_launch_file_reads_parameter_files_that_exist():
    constants = _launch_constants()
    config = ROOT / constants['CONFIG_DIR']
    assert sorted(constants['PROBLEMS']) == sorted(p.stem for p in config.glob('*.yaml'))
    tree = ast.parse(LAUNCH_FILE.read_text())
    argument = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                    and getattr(n.func, 'id', '') == 'DeclareLaunchArgument')
    default = next(ast.literal_eval(k.value) for k in argument.keywords if k.arg == 'default_value')
    assert (config / f'{default}.yaml').is_file()


def _declared_default(executable: str, parameter: str):
    """The default value that the node's module gives ``parameter`` in its ``declare_parameter`` call."""
    module = _console_scripts()[executable].split(':')[0]
    source = (ROOT / (module.replace('.', '/') + '.py')).read_text()
    tree = ast.parse(source)
    constants = {target.id: node.value for node in ast.walk(tree) if isinstance(node, ast.Assign)
                 for target in node.targets if isinstance(target, ast.Name)}
    call = next(node for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, 'attr', '') == 'declare_parameter'
                and ast.literal_eval(node.args[0]) == parameter)
    value = call.args[1]
    return ast.literal_eval(constants[value.id] if isinstance(value, ast.Name) else value)


@pytest.mark.parametrize('executable, parameter', [
    ('sim_node', 'control_timeout_s'), ('sim_node', 'control_timeout_action'),
    ('dnn_node', 'state_timeout_s'), ('recorder_node', 'flush_period_s'),
])
def test_readme_gives_each_fallback_parameter_with_its_declared_default(executable, parameter):
    """README's "When something fails" names the parameters that set the fallbacks, with the nodes' own defaults."""
    readme = (ROOT / 'README.md').read_text()
    section = readme.split('## When something fails', 1)[1].split('\n## ', 1)[0]
    default = _declared_default(executable, parameter)
    if isinstance(default, str):
        assert f'`{parameter}: {default}` (the default)' in section
    else:  # "`name` of wall time, default 1 s"
        assert re.search(rf'`{parameter}`[^;`]{{0,40}}, default {default:g} s', section), (parameter, default)


@pytest.mark.parametrize('problem', list(PROBLEMS))
def test_the_flight_options_file_is_the_problems_flight_options_as_declared_parameters(problem):
    """config/flight/<problem>.yaml holds dnn_node's parameters exactly as ``learning.flight_options`` gives them
    for the default set (every one, an option that is off at its off value), each declared with that type."""
    from lander_guidance.learning.flight_options import flight_options
    from lander_sim.problems import get_problem

    content = yaml.safe_load((ROOT / 'config' / 'flight' / f'{_slug(problem)}.yaml').read_text())
    assert list(content) == ['dnn_node'] and list(content['dnn_node']) == ['ros__parameters']
    parameters = content['dnn_node']['ros__parameters']
    assert parameters == flight_options(problem).node_parameters(problem=get_problem(problem))
    _, declared = _declared('dnn_node')
    for key, value in parameters.items():
        assert _yaml_type(value) == declared[key], (key, value)
