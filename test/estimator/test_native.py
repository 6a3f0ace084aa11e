"""The tape's native code (model/native.py) against the tape's interpreter (model/tape.py)."""
import logging
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices, run_filter
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet, native, wheel_inputs
from vehicle_estimator.model import tape as tp

from .test_tape import STRUCTURES, filter_problem, interpreted, random_states, system_of

pytestmark = pytest.mark.skipif(shutil.which(native.compiler()[0]) is None, reason='no C compiler')


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    """An empty cache folder, and the loaded libraries forgotten, for this test only."""
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    monkeypatch.setattr(native, '_LOADED', {})
    monkeypatch.setattr(native, '_warned', set())
    return native.cache_dir()


@pytest.mark.parametrize('structure', range(len(STRUCTURES)))
def test_native_code_gives_the_interpreters_bits(structure):
    kw = STRUCTURES[structure]
    sysm = system_of(kw)
    assert sysm.tape.native != 0
    reference = interpreted(sysm)
    rng = np.random.default_rng(100 + structure)
    states = list(random_states(sysm, rng, 40))
    lifted = sysm.initial_state(20.0)
    lifted[4] = 0.6                          # a lifted wheel: both leave the recorded branch
    oks = []
    for chi, steer, w in [*states, (lifted, 0.0, wheel_inputs(20.0))]:
        *a, ok_a = tp.tape_linearise(*sysm.tape.args(), chi, steer, w, sysm.eta)
        *b, ok_b = tp.tape_linearise(*reference.args(), chi, steer, w, sysm.eta)
        assert ok_a == ok_b
        oks.append(ok_a)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert not oks[-1] and sum(oks) >= 30


def test_the_filter_runs_the_same_with_and_without_native_code():
    sysm, nm, Y, U = filter_problem(7)
    runs = []
    assert sysm.tape.native != 0
    for native in ('auto', 'off'):
        runs.append(run_filter(ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), np.eye(7) * 0.01,
                                                    EKFOptions(native=native)), Y, U))
    assert runs[0].chi.shape == (300, 7)
    np.testing.assert_array_equal(runs[0].chi, runs[1].chi)
    np.testing.assert_array_equal(runs[0].std, runs[1].std)


def test_a_structure_is_compiled_once_then_loaded_from_the_cache(own_cache, monkeypatch):
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('b',))
    first = native.attach(interpreted(sysm))
    assert first.native != 0
    built = list(own_cache.glob('linearise-*.so'))
    assert len(built) == 1

    def no_compiler(*args, **kwargs):
        raise AssertionError('compiled again')

    # as a fresh process would: the library not loaded yet, and any compile an error
    monkeypatch.setattr(native, '_LOADED', {})
    monkeypatch.setattr(native.subprocess, 'run', no_compiler)
    again = native.attach(interpreted(sysm))
    assert again.native != 0
    assert list(own_cache.glob('linearise-*.so')) == built


def test_a_damaged_cached_object_is_built_again(own_cache):
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b'))
    tape = interpreted(sysm)
    path = native.build(native.c_source(tape))
    path.write_bytes(b'not an ELF object')
    again = native.attach(tape)
    assert again.native != 0
    assert path.read_bytes()[:4] == b'\x7fELF'
    chi = sysm.initial_state(20.0)
    chi[1:5] = [0.1, 0.05, 0.1, 0.01]
    for x, y in zip(tp.tape_linearise(*again.args(), chi, 0.02, wheel_inputs(20.0), sysm.eta),
                    tp.tape_linearise(*tape.args(), chi, 0.02, wheel_inputs(20.0), sysm.eta)):
        np.testing.assert_array_equal(x, y)


def test_without_a_compiler_the_interpreter_runs_and_a_warning_says_why(own_cache, monkeypatch, caplog):
    monkeypatch.setenv('VEHICLE_ESTIMATOR_CC', 'no-such-compiler --flag')
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h',))
    with caplog.at_level(logging.WARNING, logger=native.__name__):
        tape = sysm.tape
        ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b')).tape
    assert tape.native == 0
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 1 and 'no-such-compiler' in warnings[0] and 'interpreter' in warnings[0]
    assert not list(own_cache.glob('*.so'))
    chi = sysm.initial_state(20.0)
    assert sysm.linearise(chi, np.array([0.0, 20.0])) is not None


def test_a_failing_compile_falls_back_and_leaves_no_partial_file(own_cache, monkeypatch, caplog):
    monkeypatch.setattr(native, 'FLAGS', native.FLAGS + ('-Werror=no-such-warning-option',))
    with caplog.at_level(logging.WARNING, logger=native.__name__):
        tape = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h',)).tape
    assert tape.native == 0
    assert 'CalledProcessError' in caplog.records[0].getMessage()
    assert not [p for p in own_cache.iterdir()]


def test_native_code_can_be_turned_off_and_the_filter_says_which_it_runs(own_cache):
    def ekf(backend='auto', **options):
        sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
        nm = NoiseMatrices(sysm.state_names, FOUR_ACCELEROMETERS, np.eye(5), np.eye(4), np.zeros((5, 4)), 0.02)
        return ExtendedKalmanFilter(sysm, nm, sysm.initial_state(10.0), np.eye(5),
                                    EKFOptions(backend=backend, **options))

    assert ekf().jacobians == 'forward mode, native code'
    assert ekf(jacobian='complex_step').jacobians == 'complex step'
    shutil.rmtree(own_cache)
    for backend in ('auto', 'reference'):        # the compiled sample and the Python path
        f = ekf(backend, native='off')
        assert f.jacobians == 'forward mode, tape interpreter'
        f.step(np.zeros(4), np.array([0.01, 10.0]))
        f.step(np.zeros(4), np.array([0.01, 10.0]))
    assert not own_cache.exists()               # no compiler called, nothing built



def test_the_source_is_deterministic_and_exact():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('m', 'b'))
    src = native.c_source(interpreted(sysm))
    assert src == native.c_source(interpreted(sysm))
    # constants are written as hexadecimal floats (exact), never in decimal
    consts = interpreted(sysm).const[:interpreted(sysm).start]
    assert all(float(c).hex() in src for c in consts if np.isfinite(c))
    assert src.count(f'int {native.SYMBOL}(') == 1


def test_two_processes_building_the_same_structure_at_once_both_get_it(tmp_path):
    """The node and a tool started together on a fresh machine compile the same structure at the
    same time: each writes its own file and renames it, neither reads a half-written object."""
    code = ('from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet\n'
            's = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ("h", "b", "m"))\n'
            'print(s.tape.native != 0)\n')
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    procs = [subprocess.Popen([sys.executable, '-c', code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e[-500:] for _, e in outs]
    assert [o.strip() for o, _ in outs] == ['True'] * 3
    folder = tmp_path / 'vehicle_estimator' / 'native'
    assert len(list(folder.glob('linearise-*.so'))) == 1
    assert not [p for p in folder.iterdir() if p.name.startswith('.')]       # no temporary file left


def test_the_cache_keeps_the_most_recently_used_objects(own_cache):
    own_cache.mkdir(parents=True)
    old = time.time() - 7200
    for i in range(native.KEEP + 5):
        p = own_cache / f'linearise-{i:020d}.so'
        p.write_bytes(b'')
        os.utime(p, (old + i, old + i))                   # 0 is the least recently used
    native.attach(interpreted(ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('b',))))
    left = sorted(p.name for p in own_cache.glob('linearise-*.so'))
    assert len(left) == native.KEEP
    assert f'linearise-{0:020d}.so' not in left and f'linearise-{native.KEEP + 4:020d}.so' in left


def test_without_compiled_code_the_tape_is_recorded_and_interpreted_in_python(tmp_path):
    """NUMBA_DISABLE_JIT=1 (a debugging run): the tape is still recorded, no native code is
    attached (it is called from compiled code only), and the pure-Python interpreter gives the
    compiled path's numbers."""
    code = ('import numpy as np\n'
            'from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet\n'
            's = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ("h", "b"))\n'
            'chi = s.initial_state(18.0); chi[1:5] = [0.2, 0.05, 0.1, 0.01]\n'
            '(f, y), (F, H) = s.linearise(chi, np.array([0.03, 18.0]))\n'
            f'np.savez({str(tmp_path / "py.npz")!r}, native=s.tape.native, f=f, y=y, F=F, H=H)\n')
    env = dict(os.environ, NUMBA_DISABLE_JIT='1', XDG_CACHE_HOME=str(tmp_path))
    done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    py = np.load(tmp_path / 'py.npz')
    assert int(py['native']) == 0
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b'))
    chi = sysm.initial_state(18.0)
    chi[1:5] = [0.2, 0.05, 0.1, 0.01]
    (f, y), (F, H) = sysm.linearise(chi, np.array([0.03, 18.0]))
    for name, compiled_value in (('f', f), ('y', y), ('F', F), ('H', H)):
        np.testing.assert_allclose(py[name], compiled_value, rtol=1e-13, atol=1e-13 * np.abs(compiled_value).max())
