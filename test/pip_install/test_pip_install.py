"""`pip install` of the core into a fresh virtual environment, offline, and a replay with the
installed copy, without numba and without ROS.

The fresh venv is a bare interpreter (``python -m venv --without-pip``). No index is reachable on
a clean CI machine, so the distributions pip needs come from this venv (.venv), and only those:
the closure of the declared requirements (``[project] dependencies`` with the ``[bags]``,
``[monitor]`` and ``[sim]`` extras, vehicle_source_sim's dependencies, ``[build-system] requires``,
and pip itself)
is linked into one folder, put on the fresh venv's path by a ``.pth`` file. Then
``pip install --no-index --no-build-isolation --check-build-dependencies ./src/vehicle_source_sim
'./src/vehicle_estimator[bags,monitor,sim]'`` (of a copy of the two folders, so that the build writes
nothing into the checkout) builds both packages from their metadata and installs them, non-editable,
into the fresh venv's site-packages; it fails if a declared requirement (or its version) is not
among the linked distributions. ROS 2 is not among them, and numba and llvmlite are unlinked after
the install (a platform without numba): the simulator run, the replay and an HTML report of it
(the monitor's Bokeh plots) then show that the installed copy runs on what it declares, in plain
Python. About 15 s on 2 cores (40 s while other work loads them), so in the default run.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path, PurePosixPath

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement

from .helpers import PACKAGES, REPO, name, pyproject, requirements

EXTRAS = ('bags', 'monitor', 'sim')
#: what the fresh venv loses after the install: numba and what only numba brings
WITHOUT = ('numba', 'llvmlite')


def closure(reqs: list[Requirement]) -> dict[str, metadata.Distribution]:
    """The distributions of this venv that ``reqs`` need, with what they need in turn (markers
    and extras evaluated as pip does), without this workspace's packages."""
    out: dict[str, metadata.Distribution] = {}
    todo = [(r, frozenset(r.extras)) for r in reqs]
    seen = set()
    while todo:
        req, extras = todo.pop()
        key = (name(req), extras)
        if key in seen or name(req) in {name(p) for p in PACKAGES}:
            continue
        seen.add(key)
        try:
            dist = metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            pytest.fail(f'{req} is declared but not installed in {sys.prefix}: run `make setup`')
        assert req.specifier.contains(dist.version, prereleases=True), f'{req}: {sys.prefix} has {dist.version}'
        out[name(req)] = dist
        for line in dist.requires or []:
            sub = Requirement(line)
            envs = [dict(default_environment(), extra=e) for e in (extras or {''})]
            if sub.marker is None or any(sub.marker.evaluate(env) for env in envs):
                todo.append((sub, frozenset(sub.extras)))
    return out


def link_distributions(dists: dict[str, metadata.Distribution], folder: Path) -> None:
    """Links in ``folder`` to the top-level entries (packages, modules, .dist-info) of ``dists``."""
    folder.mkdir()
    for dist in dists.values():
        for top in sorted({PurePosixPath(str(f)).parts[0] for f in dist.files or []}):
            source = Path(dist.locate_file(top))
            if top.startswith('..') or top == '__pycache__' or top.endswith('.pth') or not source.exists():
                continue
            if not (folder / top).exists():
                (folder / top).symlink_to(source)


def clean_env(tmp: Path) -> dict[str, str]:
    """os.environ without what would let this venv or the checkout in."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('PYTHON', 'PIP_', 'VIRTUAL_ENV', 'AMENT_', 'COLCON', 'NUMBA_'))}
    env.update(PYTHONNOUSERSITE='1', PIP_DISABLE_PIP_VERSION_CHECK='1', PIP_NO_INPUT='1',
               XDG_CACHE_HOME=str(tmp / 'cache'), MPLCONFIGDIR=str(tmp / 'mpl'), HOME=str(tmp / 'home'))
    return env


def run(args: list[str], env: dict[str, str], cwd: Path, timeout: float = 300) -> str:
    proc = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f'{" ".join(args)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}'
    return proc.stdout


@pytest.fixture(scope='module')
def fresh(tmp_path_factory):
    """(venv folder, environment, working folder) of the fresh venv with the two packages
    installed by pip, numba and llvmlite unlinked afterwards."""
    tmp = tmp_path_factory.mktemp('fresh')
    venv = tmp / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True, timeout=120)
    site = Path(run([str(venv / 'bin' / 'python'), '-c', 'import sysconfig; print(sysconfig.get_path("purelib"))'],
                    clean_env(tmp), tmp).strip())
    reqs = requirements('vehicle_estimator', EXTRAS) + requirements('vehicle_source_sim') + [Requirement('pip')]
    reqs += [Requirement(r) for p in PACKAGES for r in pyproject(p)['build-system']['requires']]
    dists = closure(reqs)
    assert not {'rclpy', 'ros-rclpy'} & set(dists), sorted(dists)
    deps = tmp / 'deps'
    link_distributions(dists, deps)
    (site / 'zz_declared_dependencies.pth').write_text(f'{deps}\n')
    for package in PACKAGES:             # a copy (links followed: share/config ...): the build writes in it
        shutil.copytree(REPO / 'src' / package, tmp / 'src' / package,
                        ignore=shutil.ignore_patterns('__pycache__', '*.egg-info', 'build'))
    env = clean_env(tmp)
    run([str(venv / 'bin' / 'python'), '-m', 'pip', 'install', '--no-index', '--no-cache-dir', '--no-build-isolation',
         '--check-build-dependencies', './src/vehicle_source_sim', f'./src/vehicle_estimator[{",".join(EXTRAS)}]'],
        env, tmp)
    for top in [p for p in deps.iterdir() if p.name.split('-')[0] in WITHOUT]:
        top.unlink()
    work = tmp / 'work'                  # no config/ or src/ above it: found only in the installed copy
    work.mkdir()
    return venv, env, work, site


def test_pip_installs_the_package_from_its_metadata(fresh):
    venv, env, work, site = fresh
    dist_info = site / 'vehicle_estimator-{}.dist-info'.format(pyproject('vehicle_estimator')['project']['version'])
    assert (site / 'vehicle_estimator' / '__init__.py').is_file() and not (site / 'vehicle_estimator').is_symlink()
    direct = json.loads((dist_info / 'direct_url.json').read_text())
    assert not direct.get('dir_info', {}).get('editable'), direct
    meta = metadata.PathDistribution(dist_info)
    project = pyproject('vehicle_estimator')['project']
    expected = [Requirement(r) for r in project['dependencies']]
    for extra, reqs in project['optional-dependencies'].items():
        for r in map(Requirement, reqs):
            marker = f'({r.marker}) and ' if r.marker else ''
            name = r.name + (f'[{",".join(sorted(r.extras))}]' if r.extras else '')
            expected.append(Requirement(f'{name}{r.specifier}; {marker}extra == "{extra}"'))
    assert sorted(map(str, map(Requirement, meta.requires))) == sorted(map(str, expected))
    scripts = {ep.name: ep.value for ep in meta.entry_points if ep.group == 'console_scripts'}
    assert scripts == project['scripts']
    assert all((venv / 'bin' / s).is_file() for s in scripts)
    share = venv / 'share' / 'vehicle_estimator'
    assert (share / 'config' / 'estimator.yaml').read_bytes() == (REPO / 'config' / 'estimator.yaml').read_bytes()
    msgs = REPO / 'src' / 'estimator_msgs' / 'msg'
    assert sorted(p.name for p in (share / 'estimator_msgs' / 'msg').iterdir()) == sorted(p.name for p in msgs.iterdir())


def test_the_installed_copy_simulates_and_replays_without_numba_and_ros(fresh):
    """A 2-s simulator run written to a bag with the installed `vehicle-estimator` command (the
    [sim] and [bags] extras), replayed through the top-level API with the shipped configuration,
    found in the installed share folder, and its parameter estimates as an HTML report ([monitor])."""
    venv, env, work, site = fresh
    out = run([str(venv / 'bin' / 'vehicle-estimator'), 'sim-to-bag', 'step_steer', '--duration', '2',
               '--out', 'bag'], env, work)
    assert '101 samples' in out, out
    code = '\n'.join([
        'import importlib.util, json, sys',
        'import vehicle_estimator as ve',
        'config = ve.load_config("config/estimator.yaml")',
        'r = ve.replay("bag", config, "out")',
        'from vehicle_estimator.monitor.report import write_html',
        'write_html({"parameters": {p: {"t": r.table["t"], "value": r.table[p], "std": r.table[p + "_std"]}',
        '                           for p in config.adapted_names}}, "out/report.html")',
        'print(json.dumps({"file": ve.__file__, "config": r.summary["config"], "steps": r.summary["steps"],',
        '                  "warnings": r.summary["warnings"], "rms": r.summary["rms_vs_truth"],',
        '                  "outputs": sorted(p.name for p in r.out.iterdir()),',
        '                  "findable": [m for m in ("numba", "llvmlite", "rclpy", "estimator_msgs")',
        '                               if importlib.util.find_spec(m)],',
        '                  "loaded": sorted({m.split(".")[0] for m in sys.modules} & {"numba", "rclpy"})}))',
    ])
    res = json.loads(run([str(venv / 'bin' / 'python'), '-c', code], env, work).splitlines()[-1])
    assert Path(res['file']).is_relative_to(site), res['file']
    assert Path(res['config']).is_relative_to(venv / 'share' / 'vehicle_estimator'), res['config']
    assert res['findable'] == [] and res['loaded'] == [], res
    assert res['steps']['estimated'] == 101 and res['warnings'] == [], res
    assert 0 < res['rms']['sideslip']['rms'] < 0.02 and 0 < res['rms']['r']['rms'] < 0.1, res['rms']
    assert {'estimates.csv', 'summary.yaml', 'states.png', 'report.html'} <= set(res['outputs']), res['outputs']
    assert 'Bokeh' in (work / 'out' / 'report.html').read_text()
