"""The workspace builds with colcon as on a real Jazzy install: `colcon list` finds exactly the
packages under src/ (COLCON_IGNORE keeps it out of .venv, test/, bags/, ...), and `colcon build`
of the whole workspace into a temporary build/install base produces the layout `ros2 run` and
`source install/setup.bash` rely on, with estimator_msgs importable from the install base,
config/ and launch/ in share/vehicle_estimator, and `config/...` paths resolved there when the
installed package runs outside the checkout.

colcon comes from `make test` (.venv/bin/colcon, see docs/development.md). About 30 s on 2 cores.
"""
import configparser
import os
import pathlib
import subprocess
import sys

import pytest

import estimator_msgs_samples as samples

pytestmark = pytest.mark.ros

REPO = samples.REPO_ROOT
COLCON = pathlib.Path(sys.prefix) / 'bin' / 'colcon'
AMENT_PYTHON_PACKAGES = ('vehicle_estimator', 'vehicle_source_sim')
PACKAGES = ('estimator_msgs',) + AMENT_PYTHON_PACKAGES
PY_SITE = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'


def _colcon(args, env, cwd, timeout):
    if not COLCON.exists():
        pytest.fail(f'{COLCON} missing: run `make test` (or `make colcon`) to install colcon')
    proc = subprocess.run([str(COLCON)] + args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f'colcon {" ".join(args)} failed:\n{proc.stdout[-6000:]}\n{proc.stderr[-6000:]}'
    return proc.stdout


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory, ros_env):
    base = tmp_path_factory.mktemp('colcon')
    _colcon(['--log-base', str(base / 'log'), 'build', '--build-base', str(base / 'build'),
             '--install-base', str(base / 'install')], env=ros_env, cwd=REPO, timeout=600)
    return base / 'install'


def test_colcon_finds_exactly_the_packages_under_src(tmp_path, ros_env):
    out = _colcon(['--log-base', str(tmp_path / 'log'), 'list'], env=ros_env, cwd=REPO, timeout=120)
    found = {}
    for line in out.splitlines():
        name, path, build_type = line.split('\t')
        found[name] = (path, build_type.strip('()'))
    for name in PACKAGES:
        assert name in found, f'colcon did not find {name}: {found}'
    assert found['estimator_msgs'][1] == 'ros.ament_cmake'
    for name in AMENT_PYTHON_PACKAGES:
        assert found[name][1] == 'ros.ament_python'
    outside = {n: p for n, (p, _) in found.items() if not p.startswith('src/')}
    assert not outside, f'packages found outside src/ (missing COLCON_IGNORE?): {outside}'


def test_estimator_msgs_install_layout(colcon_install):
    prefix = colcon_install / 'estimator_msgs'
    share = prefix / 'share' / 'estimator_msgs'
    assert samples.msg_texts(share) == samples.msg_texts(samples.SOURCE_DIR)
    for marker in ('packages', 'rosidl_interfaces'):
        assert (prefix / 'share/ament_index/resource_index' / marker / 'estimator_msgs').is_file()
    assert (share / 'package.xml').is_file()
    assert (share / 'local_setup.bash').is_file()
    assert (prefix / PY_SITE / 'estimator_msgs' / 'msg' / '__init__.py').is_file()
    assert (colcon_install / 'setup.sh').is_file()  # setup.bash needs colcon-bash, not installed here


def test_estimator_msgs_from_the_install_base_works(colcon_install, ros_env):
    """Import and serialise the colcon-built types (Python modules and C libraries of the install
    base, not the venv's copy), as a node would after `source install/setup.bash`."""
    prefix = colcon_install / 'estimator_msgs'
    env = dict(ros_env)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(prefix / PY_SITE), env.get('PYTHONPATH')]))
    env['LD_LIBRARY_PATH'] = os.pathsep.join(filter(None, [str(prefix / 'lib'), env.get('LD_LIBRARY_PATH')]))
    code = (
        'import estimator_msgs.msg as m\n'
        'from rclpy.serialization import serialize_message, deserialize_message\n'
        'x = deserialize_message(serialize_message(m.VehicleState(u=12.5, state_names=["u"])), m.VehicleState)\n'
        'assert x.u == 12.5 and list(x.state_names) == ["u"], x\n'
        'print(m.__file__)\n'
        'print("\\n".join(sorted({l.split()[-1] for l in open("/proc/self/maps")\n'
        '                         if "estimator_msgs" in l and l.rstrip().endswith(".so")})))\n'
    )
    proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                          timeout=60, cwd=colcon_install)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.split()
    assert pathlib.Path(lines[0]).is_relative_to(prefix), lines[0]
    assert len(lines) > 1 and all(pathlib.Path(p).is_relative_to(prefix) for p in lines[1:]), lines


@pytest.mark.parametrize('package', AMENT_PYTHON_PACKAGES)
def test_ament_python_install_layout(colcon_install, package):
    """What `ros2 run <package> <executable>` needs: the ament index marker, package.xml, and each
    console script in lib/<package>/ (setup.cfg install_scripts), runnable by the venv's python."""
    prefix = colcon_install / package
    assert (prefix / 'share/ament_index/resource_index/packages' / package).is_file()
    assert (prefix / 'share' / package / 'package.xml').is_file()
    assert (prefix / PY_SITE / package / '__init__.py').is_file()
    egg_infos = list((prefix / PY_SITE).glob(f'{package}-*.egg-info'))
    assert len(egg_infos) == 1, egg_infos
    entry_points = configparser.ConfigParser()
    entry_points.read(egg_infos[0] / 'entry_points.txt')
    scripts = list(entry_points['console_scripts']) if entry_points.has_section('console_scripts') else []
    assert scripts, f'{package} declares no console_scripts'
    for script in scripts:
        path = prefix / 'lib' / package / script
        assert path.is_file() and os.access(path, os.X_OK), f'{path} missing or not executable'
        shebang = path.read_text().splitlines()[0]
        assert shebang == f'#!{sys.executable}' or shebang.startswith(f'#!{sys.prefix}'), shebang


def _share_files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob('*') if p.is_file())


def test_vehicle_estimator_installs_config_and_launch(colcon_install):
    """config/ (the YAML files and noise/) and launch/ land in share/vehicle_estimator, byte for byte."""
    share = colcon_install / 'vehicle_estimator' / 'share' / 'vehicle_estimator'
    installed = _share_files(share / 'config')
    for name in ('estimator.yaml', 'ekf_node.yaml', 'sim_node.yaml', 'source_vehicle.yaml', 'noise/ekf.yaml'):
        assert name in installed, f'share/vehicle_estimator/config/{name} not installed: {installed}'
    expected = sorted(str(p.relative_to(REPO / 'config')) for p in (REPO / 'config').rglob('*.yaml'))
    assert installed == expected
    for name in expected:
        assert (share / 'config' / name).read_bytes() == (REPO / 'config' / name).read_bytes(), name
    launch_files = sorted(p.name for p in (REPO / 'launch').glob('*.launch.py'))
    assert {'demo.launch.py', 'ekf_node.launch.py'} <= set(launch_files)
    assert _share_files(share / 'launch') == launch_files
    for name in launch_files:
        assert (share / 'launch' / name).read_bytes() == (REPO / 'launch' / name).read_bytes(), name


@pytest.mark.parametrize('ament_index', [True, False], ids=['AMENT_PREFIX_PATH', 'no-ament-index'])
def test_installed_package_finds_its_config(colcon_install, ros_env, tmp_path, ament_index):
    """Outside the checkout, `config:=config/estimator.yaml` resolves to the installed share folder
    (through ament_index_python with AMENT_PREFIX_PATH set, else from the module's install prefix),
    and the configuration loads from there (its noise file relative to it)."""
    prefixes = [colcon_install / p for p in AMENT_PYTHON_PACKAGES]
    env = dict(ros_env)
    env['PYTHONPATH'] = os.pathsep.join([str(p / PY_SITE) for p in prefixes] + [env.get('PYTHONPATH', '')])
    env.pop('AMENT_PREFIX_PATH', None)
    if ament_index:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(str(p) for p in prefixes)
    code = (
        'import vehicle_estimator, vehicle_estimator.config as C\n'
        'p = C.resolve_path("config/estimator.yaml")\n'
        'cfg = C.load(p)\n'
        'print(vehicle_estimator.__file__); print(p.resolve()); print(C.resolve_path("config/ekf_node.yaml"))\n'
        'print(C.resolve_path("config/no_such_file.yaml"))\n'
    )
    proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    module, estimator, ekf_params, missing = proc.stdout.split()
    prefix = colcon_install / 'vehicle_estimator'
    assert pathlib.Path(module).is_relative_to(prefix), module
    assert pathlib.Path(estimator) == (prefix / 'share/vehicle_estimator/config/estimator.yaml').resolve()
    assert pathlib.Path(ekf_params).resolve() == (prefix / 'share/vehicle_estimator/config/ekf_node.yaml').resolve()
    assert missing == 'config/no_such_file.yaml'
