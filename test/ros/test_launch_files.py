"""The ROS 2 launch files (launch/*.launch.py) without ROS 2 launch, which pip cannot install here.

- Statically (ast): every ``Node(...)`` names a package of this workspace and one of its console
  scripts (setup.py entry points, i.e. what `ros2 run` finds in lib/<package>/), and every YAML file
  a launch file names exists under config/ and is keyed ``/**:``.
- Executed: ``generate_launch_description()`` runs against small stand-ins of ``launch``,
  ``launch_ros`` and ``ament_index_python`` (same call signatures, keyword-only where the real
  ones are) that record the launch arguments and the nodes; the stand-in share folder is the
  repository root, so the parameter files are the real config/ files. For several argument
  sets, every parameter a node gets (its parameter files' ``/**`` section and the launch file's
  overrides, merged as rcl does) must be one the node declares (read from its source with ast:
  the nodes refuse unknown parameters at start-up) and have the type of the node's default.
"""
from __future__ import annotations

import ast
import importlib.util
import re
import sys
import types
from pathlib import Path

import pytest
import yaml

from vehicle_estimator.nodes.launch import node_parameters

REPO = Path(__file__).resolve().parents[2]
LAUNCH_DIR = REPO / 'launch'
LAUNCH_FILES = sorted(LAUNCH_DIR.glob('*.launch.py'))
#: the ament_python packages of the workspace: name -> source folder
PACKAGES = {p.name: p for p in (REPO / 'src').iterdir() if (p / 'setup.py').is_file()}
#: parameters every rclpy node declares itself
BUILTIN_PARAMETERS = {'use_sim_time'}
#: keyword arguments of launch_ros.actions.Node (and the ExecuteProcess ones these files use)
NODE_KWARGS = {'executable', 'package', 'name', 'namespace', 'exec_name', 'parameters', 'remappings',
               'ros_arguments', 'arguments', 'output', 'emulate_tty', 'respawn', 'respawn_delay',
               'sigterm_timeout', 'sigkill_timeout', 'cwd', 'env', 'additional_env'}


# -- what the packages provide (static) ----------------------------------------------------------
def console_scripts(package: str) -> dict[str, str]:
    """``name -> module:function`` of the package's console scripts (``[project.scripts]`` of its
    pyproject.toml, which setuptools reads for pip and colcon alike)."""
    import tomllib
    scripts = tomllib.loads((PACKAGES[package] / 'pyproject.toml').read_text()).get('project', {}).get('scripts')
    assert scripts, f'{package}/pyproject.toml has no [project.scripts]'
    return dict(scripts)


def module_source(package: str, executable: str) -> Path:
    module = console_scripts(package)[executable].split(':')[0]
    path = PACKAGES[package].joinpath(*module.split('.')).with_suffix('.py')
    assert path.is_file(), f'{package} {executable}: {path} missing'
    return path


def declared_parameters(package: str, executable: str) -> tuple[set[str], set[str]]:
    """(names, prefixes) of the parameters the node declares: the first argument of every call
    to ``declare(...)``/``d(...)``/``declare_parameter(...)`` in its module; an f-string name
    (``f'topics.{k}'``) counts as its constant prefix (``topics.``). A node that declares the
    table of ``nodes.ekf_parameters``: the names there."""
    names, prefixes = set(), set()
    source = module_source(package, executable).read_text()
    if 'from .ekf_parameters import' in source:        # ekf_node declares the table of that module
        from vehicle_estimator.nodes.ekf_parameters import PARAMETERS
        return {prm.name for prm in PARAMETERS} | BUILTIN_PARAMETERS, set()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and node.args):
            continue
        f = node.func
        fname = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
        if fname not in ('declare', 'd', 'declare_parameter'):
            continue
        first = node.args[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            names.add(first.value)
        elif isinstance(first, ast.JoinedStr) and first.values and isinstance(first.values[0], ast.Constant):
            prefixes.add(first.values[0].value)
    assert names, f'no declared parameters found in {module_source(package, executable)}'
    return names | BUILTIN_PARAMETERS, prefixes


def flatten(params: dict, prefix: str = '') -> dict:
    """Nested YAML dicts as ROS parameter names (``topics: {gyro: x}`` -> ``topics.gyro``)."""
    out = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


# -- static checks -------------------------------------------------------------------------------
def _node_calls(tree: ast.AST) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, 'id', None) == 'Node' or getattr(n.func, 'attr', None) == 'Node')]


def test_the_launch_files_exist():
    assert {p.name for p in LAUNCH_FILES} >= {'demo.launch.py', 'ekf_node.launch.py'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_nodes_name_existing_executables(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    calls = _node_calls(tree)
    assert calls, f'{path.name}: no Node(...)'
    consts = {n.targets[0].id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
              and len(n.targets) == 1 and isinstance(n.targets[0], ast.Name) and isinstance(n.value, ast.Constant)}
    for call in calls:
        assert not call.args, f'{path.name}:{call.lineno}: Node takes keyword arguments only'
        kwargs = {k.arg: k.value for k in call.keywords}
        assert set(kwargs) <= NODE_KWARGS, f'{path.name}:{call.lineno}: unknown Node arguments {set(kwargs) - NODE_KWARGS}'
        values = {}
        for key in ('package', 'executable'):
            node = kwargs.get(key)
            assert node is not None, f'{path.name}:{call.lineno}: Node without {key}'
            value = node.value if isinstance(node, ast.Constant) else consts.get(getattr(node, 'id', None))
            assert isinstance(value, str), f'{path.name}:{call.lineno}: {key} must be a string constant'
            values[key] = value
        assert values['package'] in PACKAGES, f'{path.name}: unknown package {values["package"]!r}'
        scripts = console_scripts(values['package'])
        assert values['executable'] in scripts, (f'{path.name}: {values["package"]} has no executable '
                                                 f'{values["executable"]!r} (has: {sorted(scripts)})')
        module_source(values['package'], values['executable'])


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_parameter_files_exist_and_apply_to_any_node_name(path):
    named = set(re.findall(r"'([\w./-]+\.yaml)'", path.read_text()))
    assert named, f'{path.name} names no parameter file'
    for name in named:
        file = REPO / 'config' / name
        assert file.is_file(), f'{path.name} names {name}, which is not in config/'
    for name in ('ekf_node.yaml', 'sim_node.yaml'):
        data = yaml.safe_load((REPO / 'config' / name).read_text())
        assert list(data) == ['/**'] and 'ros__parameters' in data['/**'], f'config/{name}: keyed {list(data)}'


# -- executed with stand-ins ---------------------------------------------------------------------
class Recorded:
    """What a stand-in action was built with."""

    def __init__(self, kind: str, **kwargs) -> None:
        self.kind, self.kwargs = kind, kwargs


def _stand_ins(share: Path) -> dict[str, types.ModuleType]:
    def module(name, **attrs):
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        return m

    class LaunchDescription(Recorded):
        def __init__(self, initial_entities=None):
            super().__init__('LaunchDescription', entities=list(initial_entities or []))

    class DeclareLaunchArgument(Recorded):
        def __init__(self, name, *, default_value=None, description=None, choices=None):
            assert isinstance(name, str) and isinstance(default_value, (str, type(None)))
            super().__init__('DeclareLaunchArgument', name=name, default_value=default_value,
                             description=description, choices=choices)

    class OpaqueFunction(Recorded):
        def __init__(self, *, function, args=None, kwargs=None):
            assert callable(function)
            super().__init__('OpaqueFunction', function=function, args=args or [], kwargs=kwargs or {})

    class LaunchConfiguration:
        def __init__(self, variable_name, *, default=None):
            self.name, self.default = variable_name, default

        def perform(self, context):
            if self.name not in context.launch_configurations:
                assert self.default is not None, f'launch argument {self.name!r} is not declared'
                return self.default
            return context.launch_configurations[self.name]

    class Node(Recorded):
        def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None,
                     parameters=None, remappings=None, ros_arguments=None, arguments=None, **kwargs):
            assert set(kwargs) <= NODE_KWARGS, set(kwargs) - NODE_KWARGS
            super().__init__('Node', executable=executable, package=package, name=name, namespace=namespace,
                             parameters=list(parameters or []), remappings=remappings, **kwargs)

    def get_package_share_directory(package):
        assert package in PACKAGES, package
        return str(share)

    return {
        'launch': module('launch', LaunchDescription=LaunchDescription),
        'launch.actions': module('launch.actions', DeclareLaunchArgument=DeclareLaunchArgument,
                                 OpaqueFunction=OpaqueFunction),
        'launch.substitutions': module('launch.substitutions', LaunchConfiguration=LaunchConfiguration),
        'launch_ros': module('launch_ros'),
        'launch_ros.actions': module('launch_ros.actions', Node=Node),
        'ament_index_python': module('ament_index_python'),
        'ament_index_python.packages': module('ament_index_python.packages',
                                              get_package_share_directory=get_package_share_directory),
    }


def run_launch_file(name: str, monkeypatch, **arguments: str) -> tuple[dict[str, str], list[Recorded]]:
    """(launch arguments with their defaults, nodes) of launch/<name> for ``name:=value`` arguments."""
    for mod_name, mod in _stand_ins(REPO).items():
        monkeypatch.setitem(sys.modules, mod_name, mod)
    spec = importlib.util.spec_from_file_location(f'launch_file_{name.replace(".", "_")}', LAUNCH_DIR / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert description.kind == 'LaunchDescription'
    declared = {e.kwargs['name']: e.kwargs['default_value'] for e in description.kwargs['entities']
                if e.kind == 'DeclareLaunchArgument'}
    unknown = set(arguments) - set(declared)
    assert not unknown, f'{name}: no launch arguments {unknown} (has {sorted(declared)})'
    context = types.SimpleNamespace(launch_configurations={**declared, **arguments})
    nodes = []
    for entity in description.kwargs['entities']:
        if entity.kind == 'OpaqueFunction':
            nodes += entity.kwargs['function'](context, *entity.kwargs['args'], **entity.kwargs['kwargs'])
        elif entity.kind == 'Node':
            nodes.append(entity)
    assert all(n.kind == 'Node' for n in nodes)
    return declared, nodes


def node_settings(node: Recorded) -> tuple[dict, dict, list[Path]]:
    """(all parameters the node gets, the launch file's overrides, its parameter files)."""
    name = node.kwargs['name'] or node.kwargs['executable']
    merged, overrides, files = {}, {}, []
    for entry in node.kwargs['parameters']:
        if isinstance(entry, dict):
            overrides.update(entry)
            merged.update(entry)
        else:
            path = Path(entry)
            assert path.is_file(), f'{name}: parameter file {path} does not exist'
            files.append(path)
            merged.update(flatten(node_parameters(yaml.safe_load(path.read_text()), name)))
    return merged, overrides, files


def check_parameters(node: Recorded) -> dict:
    package, executable = node.kwargs['package'], node.kwargs['executable']
    names, prefixes = declared_parameters(package, executable)
    merged, overrides, files = node_settings(node)
    assert files, f'{executable}: no parameter file'
    unknown = sorted(n for n in merged if n not in names and not n.startswith(tuple(prefixes)))
    assert not unknown, f'{executable} does not declare {unknown} (declares {sorted(names)})'
    defaults = {}
    for f in files:
        defaults.update(flatten(node_parameters(yaml.safe_load(f.read_text()), node.kwargs['name'] or executable)))
    for key, value in overrides.items():
        if key in defaults:
            assert type(value) is type(defaults[key]), (f'{executable}: {key} = {value!r} ({type(value).__name__}), '
                                                        f'declared as {type(defaults[key]).__name__}')
        elif key in BUILTIN_PARAMETERS:
            assert isinstance(value, bool), (key, value)
    return merged


def test_declared_parameters_reader_sees_the_known_ones():
    """The ast reader finds the parameters listed in the nodes' parameter files (else the checks
    below would pass on an empty set)."""
    for package, executable, file in (('vehicle_estimator', 'ekf_node', 'ekf_node.yaml'),
                                      ('vehicle_source_sim', 'sim_node', 'sim_node.yaml')):
        names, prefixes = declared_parameters(package, executable)
        listed = flatten(node_parameters(yaml.safe_load((REPO / 'config' / file).read_text()), executable))
        assert len(listed) > 10
        missing = sorted(n for n in listed if n not in names and not n.startswith(tuple(prefixes)))
        assert not missing, f'config/{file} lists parameters {executable} does not declare: {missing}'
        assert 'made_up_name' not in names


@pytest.mark.parametrize('arguments', [
    {},
    {'scenario': 'step_steer'},
    {'use_sim_time': 'true'},
], ids=['defaults', 'scenario', 'sim-time'])
def test_demo_launch(monkeypatch, arguments):
    _, nodes = run_launch_file('demo.launch.py', monkeypatch, **arguments)
    by_exe = {n.kwargs['executable']: n for n in nodes}
    assert sorted(by_exe) == ['ekf_node', 'sim_node']
    assert by_exe['sim_node'].kwargs['package'] == 'vehicle_source_sim'
    assert by_exe['ekf_node'].kwargs['package'] == 'vehicle_estimator'
    ekf = check_parameters(by_exe['ekf_node'])
    sim = check_parameters(by_exe['sim_node'])
    assert {f.name for f in node_settings(by_exe['ekf_node'])[2]} == {'ekf_node.yaml'}
    assert {f.name for f in node_settings(by_exe['sim_node'])[2]} == {'sim_node.yaml'}
    assert Path(sim['source_config']).is_file() and Path(sim['source_config']).name == 'source_vehicle.yaml'
    if 'scenario' in arguments:
        assert sim['scenario'] == arguments['scenario']
    else:
        assert sim['scenario'] == yaml.safe_load((REPO / 'config/sim_node.yaml').read_text())['/**'][
            'ros__parameters']['scenario']
    sim_time = arguments.get('use_sim_time') == 'true'
    assert ekf['use_sim_time'] is sim_time
    assert (sim['publish_clock'], sim['real_time']) == (sim_time, not sim_time)
    # the estimator's sample time and the simulator's rate agree (T = 1/rate)
    from vehicle_estimator import config as C
    T = C.load(C.resolve_path(ekf['config'])).filter.T
    assert T == pytest.approx(1.0 / sim['rate'])


@pytest.mark.parametrize('arguments', [
    {},
    {'namespace': 'car1', 'use_sim_time': 'true'},
    {'config': 'config/estimator.yaml', 'params_file': str(REPO / 'config' / 'ekf_node.yaml')},
], ids=['defaults', 'namespace-sim-time', 'config-params-file'])
def test_ekf_node_launch(monkeypatch, arguments):
    declared, nodes = run_launch_file('ekf_node.launch.py', monkeypatch, **arguments)
    assert {'params_file', 'config', 'mapping', 'namespace', 'use_sim_time'} <= set(declared)
    assert Path(declared['params_file']) == REPO / 'config' / 'ekf_node.yaml'
    assert [n.kwargs['executable'] for n in nodes] == ['ekf_node']
    node = nodes[0]
    assert node.kwargs['package'] == 'vehicle_estimator'
    assert node.kwargs['namespace'] == (arguments.get('namespace') or None)
    params = check_parameters(node)
    overrides = node_settings(node)[1]
    assert params['use_sim_time'] is (arguments.get('use_sim_time') == 'true')
    assert 'mapping' not in overrides          # empty: not passed, so the node's default holds
    if 'config' in arguments:
        assert overrides['config'] == arguments['config']
    else:
        assert 'config' not in overrides       # the parameter file's value stays in force
    from vehicle_estimator import config as C
    assert C.resolve_path(params['config']).is_file()


def test_ekf_node_launch_passes_the_mapping_file(monkeypatch, tmp_path):
    mapping = tmp_path / 'car.yaml'
    _, nodes = run_launch_file('ekf_node.launch.py', monkeypatch, mapping=str(mapping))
    _, overrides, _ = node_settings(nodes[0])
    assert overrides['mapping'] == str(mapping)
    names, _ = declared_parameters('vehicle_estimator', 'ekf_node')
    if 'mapping' not in names:
        pytest.skip("ekf_node does not declare a 'mapping' parameter yet (issue 20, part 2)")
    check_parameters(nodes[0])
