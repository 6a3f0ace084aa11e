"""package.xml dependencies are complete for rosdep: every top-level import (ast, lazy imports
inside functions included) of a package's Python sources has its rosdep key declared, through
the one table ``MODULE_KEYS``; imports without a rosdep key are named in a package.xml comment;
and every declared key is used (an import, a message package the nodes load by name, or a
listed reason). No ROS needed.

Sources: vehicle_estimator/ and launch/ (installed with it) for src/vehicle_estimator/package.xml,
vehicle_source_sim/ for src/vehicle_source_sim/package.xml, and test/ against vehicle_estimator's
exec and test dependencies. The rosdep keys were checked against ros/rosdistro rosdep/python.yaml
(2025): there is no key for rosbags, rich, lz4, zstd, foxglove-sdk or mcap.
"""
from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from vehicle_estimator import interface

from test.source_imports import top_level_names

REPO = Path(__file__).resolve().parents[2]
WORKSPACE_PACKAGES = {p.name for p in (REPO / 'src').iterdir() if (p / 'package.xml').is_file()}

#: top-level module -> rosdep key; None: no rosdep key (must be named in a package.xml comment)
MODULE_KEYS: dict[str, str | None] = {
    # ROS 2 packages: the key is the package name
    **{name: name for name in (
        'rclpy', 'rcl_interfaces', 'rosidl_parser', 'ament_index_python', 'launch', 'launch_ros',
        'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'std_srvs', 'rosgraph_msgs', 'nav_msgs',
        'geometry_msgs', 'builtin_interfaces', 'estimator_msgs', 'vehicle_estimator', 'vehicle_source_sim')},
    # Python packages (ros/rosdistro rosdep/python.yaml)
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'numba': 'python3-numba',
    'llvmlite': 'python3-numba',          # a dependency of numba (Debian: python3-llvmlite comes with it)
    'matplotlib': 'python3-matplotlib',
    'tornado': 'python3-tornado',
    'bokeh': 'python3-bokeh-pip',
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    'packaging': 'python3-packaging',     # test/pip_install: requirements and markers as pip reads them
    # no rosdep key
    'rosbags': None,
    'backports': None,                    # backports.zstd, installed with rosbags
    'compression': None,                  # compression.zstd: standard library from Python 3.14
    'lz4': None,
    'rich': None,
    'foxglove': None,                     # foxglove-sdk (pip), the opt-in Foxglove live server
    'mcap': None,
    'vehiclemodels': None,                # commonroad-vehicle-models (pip), the accuracy suite's CommonRoad source
    'dask': None,                         # dask[distributed] (pip), the fleet tools only
    'pyarrow': None,                      # pyarrow (pip), Parquet output: the fleet tools, replay --format parquet
}
#: declared keys that no import shows, and why
USED_WITHOUT_IMPORT = {
    'ros2launch': 'the `ros2 launch` command for launch/*.launch.py',
    'std_msgs': 'std_msgs/Header in every message the nodes exchange',
}
#: workspace packages a package imports but must not declare (the other one depends on it)
CYCLES = {('vehicle_estimator', 'vehicle_source_sim')}
#: the package.xml files and the sources whose imports they cover
SOURCES = {
    'vehicle_estimator': [REPO / 'src/vehicle_estimator/vehicle_estimator', REPO / 'launch'],
    'vehicle_source_sim': [REPO / 'src/vehicle_source_sim/vehicle_source_sim'],
}


def top_level_imports(folders: list[Path], local: set[str]) -> dict[str, set[str]]:
    """``module -> files`` of the absolute imports in the .py files under ``folders``, without the
    standard library and the names in ``local``."""
    found: dict[str, set[str]] = {}
    for folder in folders:
        for path in sorted(folder.rglob('*.py')):
            for top in top_level_names(path):
                if top not in sys.stdlib_module_names and top not in local:
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def manifest(package: str) -> tuple[dict[str, set[str]], str]:
    """(``tag -> keys``, the text of all comments) of src/<package>/package.xml."""
    path = REPO / 'src' / package / 'package.xml'
    text = path.read_text()
    root = ET.fromstring(text)
    assert root.tag == 'package' and root.get('format') == '3', path
    assert root.findtext('name') == package
    deps: dict[str, set[str]] = {}
    for tag in ('depend', 'build_depend', 'exec_depend', 'test_depend'):
        deps[tag] = {e.text.strip() for e in root.findall(tag)}
    comments = ' '.join(re.findall(r'<!--(.*?)-->', text, flags=re.S))
    return deps, comments


def message_packages() -> set[str]:
    """Packages of the message types the nodes load by name (nodes/messages.py message_class)."""
    return {t.split('/')[0] for t in interface.MESSAGE_TYPES.values()}


def _check_imports(package: str, imports: dict[str, set[str]], declared: set[str], comments: str) -> set[str]:
    """Assert each import is covered; return the keys the imports account for."""
    unknown = {m: sorted(f)[:3] for m, f in imports.items() if m not in MODULE_KEYS}
    assert not unknown, f'imports without an entry in MODULE_KEYS (add their rosdep key): {unknown}'
    used, problems = set(), []
    for module, files in sorted(imports.items()):
        key = MODULE_KEYS[module]
        where = ', '.join(sorted(files)[:2])
        if key is None:
            if not re.search(rf'\b{re.escape(module)}\b', comments):
                problems.append(f'{module} ({where}) has no rosdep key: name it in a comment of {package}/package.xml')
        elif (package, module) in CYCLES:
            assert key not in declared, f'{package} must not declare {key}: it depends on {package}'
            assert package in manifest(module)[0]['exec_depend'] | manifest(module)[0]['depend']
            assert re.search(rf'\b{module}\b', comments), f'{package}/package.xml: say why {module} is not declared'
        elif key not in declared:
            problems.append(f'{module} ({where}): add <exec_depend>{key}</exec_depend> to {package}/package.xml')
        else:
            used.add(key)
    assert not problems, '\n'.join(problems)
    return used


@pytest.mark.parametrize('package', sorted(SOURCES))
def test_every_import_has_a_declared_rosdep_key(package):
    deps, comments = manifest(package)
    runtime = deps['exec_depend'] | deps['depend']
    imports = top_level_imports(SOURCES[package], local={package})
    assert {'numpy', 'rclpy', 'yaml'} <= set(imports), sorted(imports)   # the scan sees the real imports
    used = _check_imports(package, imports, runtime, comments)
    if package == 'vehicle_estimator':
        missing = message_packages() - runtime
        assert not missing, f'message packages the nodes use, not declared: {missing}'
        used |= message_packages()
    unused = runtime - used - set(USED_WITHOUT_IMPORT) - message_packages()
    assert not unused, f'{package}/package.xml declares keys nothing uses: {sorted(unused)}'


def test_test_imports_are_declared_as_test_or_exec_dependencies():
    deps, comments = manifest('vehicle_estimator')
    declared = deps['exec_depend'] | deps['depend'] | deps['test_depend']
    local = {p.stem for p in (REPO / 'test').rglob('*.py')} | {p.name for p in (REPO / 'test').rglob('*') if p.is_dir()}
    local |= {'test'} | WORKSPACE_PACKAGES                # the tests import this workspace's packages
    imports = top_level_imports([REPO / 'test'], local=local)
    assert {'pytest', 'hypothesis'} <= set(imports), sorted(imports)
    used = _check_imports('vehicle_estimator', imports, declared, comments)
    unused = deps['test_depend'] - used
    assert not unused, f'test_depend keys no test imports: {sorted(unused)}'


def test_the_table_is_checked_against_real_imports():
    """A made-up import is reported, a key-less import must be named in a comment, a missing key
    is reported (the checks above could otherwise pass vacuously)."""
    with pytest.raises(AssertionError, match='MODULE_KEYS'):
        _check_imports('vehicle_estimator', {'made_up_module': {'x.py'}}, set(), '')
    with pytest.raises(AssertionError, match='no rosdep key'):
        _check_imports('vehicle_estimator', {'rosbags': {'x.py'}}, set(), 'nothing here')
    with pytest.raises(AssertionError, match='python3-scipy'):
        _check_imports('vehicle_estimator', {'scipy': {'x.py'}}, {'python3-numpy'}, '')
    assert _check_imports('vehicle_estimator', {'scipy': {'x.py'}, 'rosbags': {'y.py'}}, {'python3-scipy'},
                          'rosbags: pip') == {'python3-scipy'}
