"""Accuracy of the Jacobians (20) against a high-accuracy reference.

Reference: Richardson-extrapolated central differences evaluated in extended precision
(numpy longdouble, 64-bit mantissa), computed by the same model code run interpreted
(NUMBA_DISABLE_JIT=1, in a subprocess: compiled code has no longdouble). Stated bound: complex step <= 1e-9 of the largest entry.
Measured (relative to the largest entry): complex step 3e-15 at 18 m/s, 2e-11 at large slips,
1e-10 near standstill, where the reference itself limits the comparison; central differences
(relative step 1e-6, the paper's method) 2e-11 to 1e-9.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vehicle_estimator.filters.jacobian import central_difference, complex_step
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

CASES = [
    (np.array([18.0, -0.3, 0.1, 0.3, 0.03, 0.5, 1.0]), np.array([0.06, 18.3])),
    (np.array([6.0, 0.8, -0.4, -0.9, -0.05, 0.5, 1.0]), np.array([-0.3, 5.0])),   # large slips
    (np.array([0.2, 0.05, 0.0, 0.02, 0.0, 0.5, 1.0]), np.array([0.1, 0.4])),      # near standstill
]


def reference_jacobian(fn, x):
    xl = x.astype(np.longdouble)
    n = x.size
    cols_f, cols_h = [], []
    for j in range(n):
        def d(step):
            e = np.zeros(n, dtype=np.longdouble)
            e[j] = step
            fp, hp = fn((xl + e)[:, None])
            fm, hm = fn((xl - e)[:, None])
            return (fp[:, 0] - fm[:, 0]) / (2 * step), (hp[:, 0] - hm[:, 0]) / (2 * step)
        s = np.longdouble(1e-3) * max(1.0, abs(float(x[j])))
        # three-level Richardson extrapolation of the O(s^2) central difference
        d1, d2, d3 = d(s), d(s / 2), d(s / 4)
        r = [(4 * b - a) / 3 for a, b in zip(d1, d2)], [(4 * b - a) / 3 for a, b in zip(d2, d3)]
        cols_f.append((16 * r[1][0] - r[0][0]) / 15)
        cols_h.append((16 * r[1][1] - r[0][1]) / 15)
    return np.array(cols_f, dtype=float).T, np.array(cols_h, dtype=float).T


def make_system():
    return ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS + ('roll_rate',)), adapted=('h', 'b'))


def case_state(chi):
    chi = chi.copy()
    chi[5:] = [0.347, 1.1]
    return chi


def dump_reference(path: str) -> None:
    """Run with NUMBA_DISABLE_JIT=1: reference Jacobians and plain values of every case."""
    sysm = make_system()
    out = {}
    for i, (chi, inputs) in enumerate(CASES):
        chi = case_state(chi)
        fn = lambda c: sysm.evaluate(c, inputs.astype(c.dtype))  # noqa: E731
        out[f'F{i}'], out[f'H{i}'] = reference_jacobian(fn, chi)
        out[f'f{i}'], out[f'y{i}'] = sysm.evaluate(chi, inputs)
    np.savez(path, **out)


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp('jac') / 'ref.npz'
    root = Path(__file__).resolve().parents[2]
    code = f'import sys; sys.path.insert(0, {str(root)!r}); from test.estimator.test_jacobian import dump_reference; dump_reference({str(path)!r})'
    subprocess.run([sys.executable, '-c', code], check=True, timeout=300,
                   env={**os.environ, 'NUMBA_DISABLE_JIT': '1'})
    return np.load(path)


@pytest.mark.parametrize('i', range(len(CASES)))
def test_complex_step_jacobian_against_extended_precision_reference(reference, i):
    chi, inputs = CASES[i]
    sysm = make_system()
    chi = case_state(chi)
    fn = lambda c: sysm.evaluate(c, inputs.astype(c.dtype))  # noqa: E731
    Fref, Href = reference[f'F{i}'], reference[f'H{i}']
    (f, y), (F, H) = complex_step(fn, chi)
    scale_F = np.abs(Fref).max()
    scale_H = np.abs(Href).max()
    err_cs = max(np.abs(F - Fref).max() / scale_F, np.abs(H - Href).max() / scale_H)
    (_, _), (Fc, Hc) = central_difference(fn, chi)
    err_cd = max(np.abs(Fc - Fref).max() / scale_F, np.abs(Hc - Href).max() / scale_H)
    assert err_cs < 1e-9
    assert err_cs < err_cd          # the complex step is the more accurate of the two
    f_plain, y_plain = sysm.evaluate(chi, inputs)
    assert np.allclose(f, f_plain, rtol=1e-14, atol=1e-12) and np.allclose(y, y_plain, rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize('i', range(len(CASES)))
def test_compiled_model_equals_the_interpreted_reference(reference, i):
    # the same source run by numba and by the interpreter gives the same numbers (issue 8)
    chi, inputs = CASES[i]
    f, y = make_system().evaluate(case_state(chi), inputs)
    assert np.allclose(f, reference[f'f{i}'], rtol=1e-13, atol=1e-12)
    assert np.allclose(y, reference[f'y{i}'], rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize('i', range(len(CASES)))
def test_forward_mode_jacobian_against_extended_precision_reference(reference, i):
    # the tape (model/tape.py) is held to the same bound as the complex step; a case with a
    # lifted wheel (case 1) leaves the tape's recorded branch and must say so
    chi, inputs = CASES[i]
    sysm = make_system()
    chi = case_state(chi)
    lin = sysm.linearise(chi, inputs)
    lifted = sysm.outputs(chi, inputs).Fz.min() < 0.0
    assert (lin is None) == lifted
    if lifted:
        return
    (f, y), (F, H) = lin
    Fref, Href = reference[f'F{i}'], reference[f'H{i}']
    err = max(np.abs(F - Fref).max() / np.abs(Fref).max(), np.abs(H - Href).max() / np.abs(Href).max())
    assert err < 1e-9
    assert np.allclose(f, reference[f'f{i}'], rtol=1e-13, atol=1e-12)
