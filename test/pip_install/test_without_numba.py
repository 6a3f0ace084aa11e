"""Without numba (not importable, as where it cannot be installed) the package imports and runs the
same numerics as plain Python: `_numba_cache.njit` returns the functions themselves, the compiled
sample (filters/compiled.py) runs as Python, native code and the compiled bag walker and CSV
writer step aside. A replay in a subprocess with numba and llvmlite blocked gives the compiled
replay's numbers.

Tolerance: on the machine this was written on the two are bit-identical (the same IEEE operations
in the same order; numba does not contract into FMA without fastmath). Compiled code may still
round differently from CPython elsewhere (its own transcendental functions, vector widths), by an
ulp or so per operation; over the 101 samples of the run such differences stay far below 1e-9
of each column's magnitude, the bound used.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags

REPO = Path(__file__).resolve().parents[2]

BLOCK = "import sys\nfor m in ('numba', 'llvmlite'):\n    sys.modules[m] = None\n"


def python_without_numba(code: str, timeout: float = 300) -> str:
    proc = subprocess.run([sys.executable, '-c', BLOCK + code], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    sim = vss.simulate('step_steer', seed=3, duration=2.0)
    return bags.write_sim_bag(sim, tmp_path_factory.mktemp('bag') / 'step_steer')


def test_the_package_imports_without_numba():
    out = python_without_numba('\n'.join([
        'import inspect',
        'import vehicle_estimator as ve',
        'from vehicle_estimator import _numba_cache, bags, cli, estimator, identification',
        'from vehicle_estimator.filters import compiled',
        'from vehicle_estimator.bags import _csv, mcapio',
        'est = ve.Estimator(ve.load_config("config/estimator.yaml"))',
        'est.step([0.0] * len(est.sensor_names), 0.0, 15.0)',
        'assert not _numba_cache.have_numba() and inspect.isfunction(compiled.ekf_step)',
        'assert mcapio._walker() is None and _csv.format_rows([[1.0]], [False], -1, [0]) is None',
        'assert not any(m.split(".")[0] in ("numba", "llvmlite", "rclpy") for m, v in sys.modules.items() if v)',
        'print(est.ekf.jacobians)',
    ]))
    assert out.split() == ['forward', 'mode,', 'tape', 'interpreter'], out


def test_a_replay_without_numba_gives_the_compiled_numbers(sim_bag, tmp_path):
    compiled = bags.replay(sim_bag, REPO / 'config' / 'estimator.yaml', tmp_path / 'compiled', plots=False)
    python_without_numba('\n'.join([
        'import numpy as np',
        'from vehicle_estimator import bags',
        f'r = bags.replay({str(sim_bag)!r}, "config/estimator.yaml", {str(tmp_path / "plain")!r}, plots=False)',
        f'np.savez({str(tmp_path / "plain.npz")!r}, **{{k: np.asarray(v) for k, v in r.table.items()}})',
    ]))
    plain = np.load(tmp_path / 'plain.npz')
    assert compiled.steps == 101 and sorted(plain.files) == sorted(compiled.table)
    for key in plain.files:
        a, b = np.asarray(compiled.table[key]), plain[key]
        assert a.shape == b.shape and a.dtype == b.dtype, key
        if a.dtype.kind == 'f':
            scale = max(1.0, float(np.nanmax(np.abs(a), initial=0.0)))
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * scale, equal_nan=True, err_msg=key)
        else:
            np.testing.assert_array_equal(b, a, err_msg=key)
