"""Dependencies run one way: lander_sim (models, problems, integrator, episode rule, message codec, spinning,
simulator node) imports nothing from lander_guidance, which builds on it."""
import ast
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / 'lander_sim'

# Run in a fresh interpreter: a finder first on sys.meta_path refuses lander_guidance, then every module of
# lander_sim is imported. It prints the modules it imported, one a line.
_BLOCKED_IMPORT = textwrap.dedent('''
    import importlib
    import pkgutil
    import sys

    class RefuseLanderGuidance:
        def find_spec(self, name, path=None, target=None):
            if name == 'lander_guidance' or name.startswith('lander_guidance.'):
                raise ImportError(f'{name} is blocked: lander_sim must not import it')
            return None

    sys.meta_path.insert(0, RefuseLanderGuidance())
    try:
        import lander_guidance  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit('the finder did not block lander_guidance')
    import lander_sim
    for info in pkgutil.walk_packages(lander_sim.__path__, 'lander_sim.'):
        importlib.import_module(info.name)
        print(info.name)
    leaked = sorted(m for m in sys.modules if m.split('.')[0] == 'lander_guidance')
    if leaked:
        raise SystemExit(f'lander_guidance modules loaded: {leaked}')
''')


def _source_modules() -> set[str]:
    """Module names of every .py file under lander_sim/."""
    names = set()
    for path in SIM.rglob('*.py'):
        parts = path.relative_to(ROOT).with_suffix('').parts
        names.add('.'.join(parts[:-1] if parts[-1] == '__init__' else parts))
    return names


def test_lander_sim_imports_with_lander_guidance_blocked():
    result = subprocess.run([sys.executable, '-c', _BLOCKED_IMPORT], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    imported = set(result.stdout.split()) | {'lander_sim'}
    # every module was imported, the simulator node (rclpy and all) among them
    assert 'lander_sim.sim_node' in imported
    assert imported == _source_modules()


def test_no_import_statement_in_lander_sim_names_lander_guidance():
    """Also the imports inside functions, which importing the modules does not run."""
    offending = []
    for path in sorted(SIM.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or '']
            else:
                continue
            offending += [f'{path.relative_to(ROOT)}:{node.lineno} {n}' for n in names
                          if n.split('.')[0] == 'lander_guidance']
    assert not offending, offending
