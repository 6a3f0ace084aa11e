"""The versioned numba cache (``vehicle_estimator._numba_cache``): a change of any source of the
compiled code recompiles what depends on it, which numba's own cache does not notice when the
change is in another file than the cached function's."""
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from vehicle_estimator import _numba_cache as nc

PACKAGE = Path(nc.__file__).resolve().parent

CALLEE = 'from {imp} import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + {c}\n'
CALLER = textwrap.dedent('''\
    from {imp} import njit

    from ..model._probe_callee import f


    @njit(cache=True)
    def g(x):
        return 2.0 * f(x)
    ''')


def _copy_package(tmp_path, imp):
    pkg = tmp_path / 'pkg' / 'vehicle_estimator'
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns('__pycache__'))
    (pkg / 'model' / '_probe_callee.py').write_text(CALLEE.format(imp=imp, c=1.0))
    (pkg / 'filters' / '_probe_caller.py').write_text(CALLER.format(imp=imp))
    return pkg


def _g(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(tmp_path / 'pkg'), NUMBA_CACHE_DIR=str(tmp_path / 'cache'))
    code = ('import vehicle_estimator, vehicle_estimator.filters._probe_caller as m; '
            'print(vehicle_estimator.__file__, m.g(1.0))')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    where, value = out.stdout.split()
    assert where.startswith(str(tmp_path)), where                 # the copy ran, not the installed package
    return float(value)


def _edit_callee(pkg, imp):
    time.sleep(0.01)
    (pkg / 'model' / '_probe_callee.py').write_text(CALLEE.format(imp=imp, c=10.0))


def test_a_change_in_a_called_module_recompiles_the_caller(tmp_path):
    pkg = _copy_package(tmp_path, 'vehicle_estimator._numba_cache')
    assert _g(tmp_path) == 4.0
    _edit_callee(pkg, 'vehicle_estimator._numba_cache')
    assert _g(tmp_path) == 22.0
    assert len(list((tmp_path / 'cache' / 'vehicle_estimator').glob('numerics-*'))) == 2


def test_numbas_own_cache_keeps_the_stale_caller(tmp_path):
    """The control: what the versioned cache is for."""
    pkg = _copy_package(tmp_path, 'numba')
    assert _g(tmp_path) == 4.0
    _edit_callee(pkg, 'numba')
    assert _g(tmp_path) == 4.0                                     # still 2 * (1 + 1): stale


def test_the_digest_covers_the_compiled_sources_only(tmp_path):
    pkg = tmp_path / 'vehicle_estimator'
    for rel in ('model/kernel.py', 'filters/compiled.py', 'estimator.py', 'bags/_csv.py', 'bags/_walk.py',
                'bags/replay.py', 'nodes/ekf_node.py'):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(f'# {rel}\n')
    digest = nc.sources_digest(pkg)
    (pkg / 'nodes/ekf_node.py').write_text('# changed\n')
    (pkg / 'bags/replay.py').write_text('# changed\n')
    assert nc.sources_digest(pkg) == digest
    for rel in ('model/kernel.py', 'filters/compiled.py', 'estimator.py', 'bags/_walk.py'):
        (pkg / rel).write_text('# changed\n')
        assert nc.sources_digest(pkg) != digest, rel
        digest = nc.sources_digest(pkg)
    (pkg / 'model' / 'new.py').write_text('x = 1\n')                 # a new module of the model counts too
    assert nc.sources_digest(pkg) != digest


def test_old_versions_are_dropped_beyond_the_most_recent(tmp_path):
    root = tmp_path / 'root'
    old = time.time() - 7200
    for i in range(6):
        d = root / f'numerics-old{i}'
        d.mkdir(parents=True)
        os.utime(d, (old + i, old + i))
    path = nc.versioned_cache_dir.__wrapped__(root)
    kept = sorted(p.name for p in root.glob('numerics-*'))
    assert path.name in kept and len(kept) == nc.KEEP
    assert kept == sorted([path.name] + [f'numerics-old{i}' for i in (3, 4, 5)])


def test_an_unwritable_cache_root_falls_back_to_numbas_default():
    assert nc.versioned_cache_dir.__wrapped__(Path('/proc/no-such-folder')) is None
