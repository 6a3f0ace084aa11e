"""pyproject.toml declares what the sources import, in the extra where it is needed: every top-level
import (ast, lazy imports inside functions included) of a package's sources is the standard
library, the package itself, a ROS 2 package (allowed only where ROS is needed), or a distribution
declared in the core dependencies or in an extra whose files it is in; and every declared
distribution is imported. The bounds are those of requirements*.txt, the version is package.xml's,
and setup.py adds only what pyproject.toml cannot say. Which distribution provides an import is
asked of this venv (``importlib.metadata.packages_distributions``). No ROS, no network needed.
"""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from test.source_imports import top_level_names

from .helpers import PACKAGES, REPO, name, pyproject, requirements

#: where each extra's imports may be, besides the core dependencies (which may be imported
#: anywhere): paths relative to the package's module folder, a folder ending in /
EXTRA_PATHS: dict[str, dict[str, tuple[str, ...]]] = {
    'vehicle_estimator': {
        'bags': ('bags/', 'experiments/', 'nodes/'),
        'monitor': ('monitor/',),
        'foxglove': ('monitor/foxglove.py',),
        'fleet': ('fleet/', 'bags/parquet.py'),
        # the simulator: simulator runs to bags, the experiments, the demo, the monitor's true values
        'sim': ('bags/cli.py', 'bags/log_design.py', 'experiments/', 'monitor/cli.py', 'nodes/demo.py'),
        # an independent vehicle model for the accuracy suite
        'validate': ('experiments/commonroad.py',),
    },
    'vehicle_source_sim': {
        'plots': ('plotting.py',),
        'nodes': ('nodes/',),
    },
}
#: files that run only on a ROS 2 install (rclpy and the message packages are not on PyPI)
ROS_PATHS = {
    'vehicle_estimator': ('nodes/', 'monitor/ros.py', 'monitor/cli.py',
                          'config.py'),         # ament_index_python, where importable (share_directory)
    'vehicle_source_sim': ('nodes/',),
}
#: ROS 2 packages (a Jazzy install, or the wheels of requirements-ros.txt here)
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'rosidl_parser', 'ament_index_python', 'launch', 'launch_ros', 'std_msgs',
               'sensor_msgs', 'diagnostic_msgs', 'std_srvs', 'rosgraph_msgs', 'nav_msgs', 'geometry_msgs',
               'builtin_interfaces', 'estimator_msgs'}
#: imports covered by another declared distribution, and why
COMES_WITH = {'llvmlite': 'numba'}          # numba pins the llvmlite it works with; used for numba intrinsics
#: standard library in later Python versions (the import is guarded)
LATER_STDLIB = {'compression'}              # compression.zstd, Python 3.14


def imports(package: str) -> dict[str, set[str]]:
    """``module -> files`` (relative to the module folder) of the absolute top-level imports in
    the package's sources, without the standard library and the package itself."""
    root = REPO / 'src' / package / package
    found: dict[str, set[str]] = {}
    for path in sorted(root.rglob('*.py')):
        for top in top_level_names(path):
            if top not in sys.stdlib_module_names and top not in LATER_STDLIB and top != package:
                found.setdefault(top, set()).add(path.relative_to(root).as_posix())
    return found


def _within(file: str, paths: tuple[str, ...]) -> bool:
    return any(file.startswith(p) if p.endswith('/') else file == p for p in paths)


def check(package: str, found: dict[str, set[str]], declared: dict[str, set[str]],
          distributions: dict[str, list[str]]) -> set[tuple[str, str]]:
    """Assert each import in ``found`` is declared where it is (``declared``: group -> canonical
    names, '' the core); return the (group, distribution) pairs the imports use."""
    used, problems = set(), []
    for module, files in sorted(found.items()):
        for file in sorted(files):
            if module in ROS_MODULES:
                if not _within(file, ROS_PATHS[package]):
                    problems.append(f'{file} imports the ROS 2 package {module}: add the file to ROS_PATHS or '
                                    'keep ROS out of it')
                continue
            dists = {name(d) for d in distributions.get(COMES_WITH.get(module, module), [])}
            dists |= {name(COMES_WITH[module])} if module in COMES_WITH else set()
            if not dists:
                problems.append(f'{file} imports {module}, which no installed distribution provides')
                continue
            groups = [''] + [g for g, paths in EXTRA_PATHS[package].items() if _within(file, paths)]
            hits = {(g, d) for g in groups for d in dists & declared.get(g, set())}
            if not hits:
                where = ' or '.join(f'[{g}]' if g else 'dependencies' for g in groups)
                problems.append(f'{file} imports {module} ({", ".join(sorted(dists))}): declare it in {where} of '
                                f'src/{package}/pyproject.toml')
            used |= hits
    assert not problems, '\n'.join(problems)
    return used


def declared_groups(package: str) -> dict[str, set[str]]:
    project = pyproject(package)['project']
    groups = {'': {name(Requirement(r)) for r in project['dependencies']}}
    for extra, reqs in project.get('optional-dependencies', {}).items():
        groups[extra] = {name(Requirement(r)) for r in reqs}
    return groups


@pytest.mark.parametrize('package', PACKAGES)
def test_every_import_is_declared_in_its_extra_and_every_declaration_used(package):
    found = imports(package)
    assert {'numpy', 'yaml', 'rclpy'} <= set(found), sorted(found)        # the scan sees the real imports
    declared = declared_groups(package)
    assert set(EXTRA_PATHS[package]) == set(declared) - {''}, 'each extra needs its paths in EXTRA_PATHS'
    used = check(package, found, declared, packages_distributions())
    root = REPO / 'src' / package / package
    unused = []
    for group, dists in declared.items():
        paths = EXTRA_PATHS[package].get(group, ('',))
        if group and not any((root / p).exists() for p in paths):
            continue                    # none of the extra's files here
        unused += [f'[{group}] {d}' if group else d for d in sorted(dists) if (group, d) not in used]
    assert not unused, f'src/{package}/pyproject.toml declares what nothing imports there: {unused}'


def test_the_check_reports_what_is_not_declared_where_it_is_imported():
    """A made-up import, an import in a file outside its extra's paths and ROS outside ROS_PATHS
    are reported (the test above could otherwise pass vacuously)."""
    dists = {'rosbags': ['rosbags'], 'numpy': ['numpy'], 'llvmlite': ['llvmlite']}
    declared = {'': {'numpy', 'numba'}, 'bags': {'rosbags'}}
    with pytest.raises(AssertionError, match='no installed distribution'):
        check('vehicle_estimator', {'made_up_module': {'filters/ekf.py'}}, declared, dists)
    with pytest.raises(AssertionError, match=r'declare it in dependencies'):
        check('vehicle_estimator', {'rosbags': {'filters/ekf.py'}}, declared, dists)
    with pytest.raises(AssertionError, match='ROS 2 package rclpy'):
        check('vehicle_estimator', {'rclpy': {'filters/ekf.py'}}, declared, dists)
    assert check('vehicle_estimator', {'rosbags': {'bags/bagfile.py'}, 'numpy': {'model/kernel.py'},
                                       'llvmlite': {'model/_ccall.py'}}, declared, dists) == {
        ('bags', 'rosbags'), ('', 'numpy'), ('', 'numba')}


def _pinned() -> dict[str, tuple[str, str]]:
    """``canonical name -> (specifier, file)`` of requirements*.txt."""
    out = {}
    for path in sorted(REPO.glob('requirements*.txt')):
        for line in path.read_text().splitlines():
            line = line.split('#')[0].strip()
            if line and not line.startswith('-'):
                r = Requirement(line)
                out[name(r)] = (str(r.specifier), path.name)
    return out


@pytest.mark.parametrize('package', PACKAGES)
def test_bounds_are_those_of_the_requirements_files(package):
    pinned = _pinned()
    project = pyproject(package)['project']
    reqs = [Requirement(r) for r in project['dependencies']]
    reqs += [Requirement(r) for extra in project.get('optional-dependencies', {}).values() for r in extra]
    differ = [f'{r} (pyproject.toml) vs {pinned[name(r)][0] or "no bound"} ({pinned[name(r)][1]})'
              for r in reqs if name(r) in pinned and str(r.specifier) != pinned[name(r)][0]]
    assert not differ, differ


@pytest.mark.parametrize('package', PACKAGES)
def test_version_is_package_xml_s_and_setup_py_adds_only_what_pyproject_cannot(package):
    project = pyproject(package)['project']
    manifest = ET.parse(REPO / 'src' / package / 'package.xml').getroot()
    assert project['name'] == manifest.findtext('name') == package
    assert project['version'] == manifest.findtext('version')
    tree = ast.parse((REPO / 'src' / package / 'setup.py').read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == 'setup']
    assert len(calls) == 1
    keywords = {k.arg: k.value for k in calls[0].keywords}
    # license and requires-python: pyproject.toml says why they come from setup.py
    assert set(keywords) == {'packages', 'data_files', 'license', 'python_requires'}, sorted(keywords)
    assert sorted(project['dynamic']) == ['license', 'requires-python']
    assert ast.literal_eval(keywords['license']) == manifest.findtext('license')


def test_the_installed_version_is_pyproject_s():
    import vehicle_estimator
    assert vehicle_estimator.__version__ == pyproject('vehicle_estimator')['project']['version']
    assert requirements('vehicle_estimator', ('bags',))                  # the helper reads the extras
