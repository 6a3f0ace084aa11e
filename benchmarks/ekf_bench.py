"""EKF step timing against a peer (filterpy's ExtendedKalmanFilter), in one run.

    .venv/bin/python benchmarks/ekf_bench.py [--steps N]

For each case (states / sensors) it times one full sample — propagation (18) from the previous
sample (RK4 with the inputs of the interval, the transition matrix of that step), sensor
correction (19), both Jacobians (20) of the full Pacejka model — through:

* ``kernel``: the compiled sample alone, as ``step`` calls it (``filters.compiled.ekf_step_into``:
  forward-mode Jacobians, results written into buffers kept between calls),
* ``api``: ``ExtendedKalmanFilter.step`` (the kernel plus its Python wrapper),
* ``block``: ``ExtendedKalmanFilter.run`` over all samples at once, per sample (the replay's path;
  the median and 90th percentile are over ``BLOCK_RUNS`` runs of the whole block, each including
  the allocation of its output arrays),
* ``api-cs``: ``ExtendedKalmanFilter.step`` with ``jacobian='complex_step'`` (the previous default),
* ``reference``: the readable Python path of ``ekf.py`` (same numbers, see test_compiled.py),
* ``filterpy``: the same model and sensors driven through ``filterpy.kalman.ExtendedKalmanFilter``
  (its predict, with the same RK4 step and transition matrix, then its update), a peer a user might
  pick. It is given our fastest Jacobians (``ObserverSystem.linearise``, the same forward mode as
  ours); its h(x) and the RK4 stages' f(x) come from the public single-state calls
  ``ObserverSystem.evaluate`` and ``derivatives``;
* ``filterpy-lean``: the same peer taking h(x) and the first stage's f(x) from the very
  linearisation that gave its Jacobians (one model pass per linearisation point, as ours), the
  leanest use of filterpy here;
* ``filterpy-cs``: the same peer with complex-step Jacobians through the public batch evaluation
  (``ObserverSystem.evaluate``), what a user who writes the Jacobians himself would do. The
  ``peer/ours`` column is always against ``filterpy``; the ``lean/ours`` column against
  ``filterpy-lean``.

Where the formulations coincide (no correlation term S, no gating, one RK4 step) the estimates
of ours and filterpy's are compared over the run and must agree to 1e-9 (relative). Medians and
90th percentiles of per-sample wall time on one core; the real-time factor is T / median.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from machine import describe  # benchmarks/machine.py (run as a script from any folder)

from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices
from vehicle_estimator.filters import compiled, propagation
from vehicle_estimator.filters._arguments import step_buffers
from vehicle_estimator.filters.jacobian import complex_step
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet, wheel_inputs

T = 0.02
BLOCK_RUNS = 5          # the block path is timed per run (N samples): median of these runs
CASES = [
    ('5 states, 4 sensors', (), FOUR_ACCELEROMETERS),
    ('7 states (h, b), 4 sensors', ('h', 'b'), FOUR_ACCELEROMETERS),
    ('9 states (m, Ixx, Izz, b), 6 sensors', ('m', 'Ixx', 'Izz', 'b'), FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate')),
]


def problem(adapted, sensors, N, seed=0):
    sysm = ObserverSystem(SensorSet.from_names(sensors), adapted=adapted)
    n, m = sysm.n, sysm.m
    rng = np.random.default_rng(seed)
    Q = np.diag(np.r_[[0.3, 0.4, 0.2, 0.3, 0.01], np.full(n - 5, 1e-2)]) ** 2
    R = np.eye(m) * 1.6 ** 2
    nm = NoiseMatrices(sysm.state_names, sensors, Q, R, np.zeros((n, m)), T)
    t = np.arange(N) * T
    U = np.column_stack([0.03 * np.sin(2 * np.pi * 0.7 * t), np.full(N, 18.0)])
    # measurements of the model itself (true parameters) plus the paper's sensor noise
    base = ObserverSystem(sysm.sensors)
    X = propagation.simulate(base, base.initial_state(18.0), U, EKFOptions(T=T))
    Y = base.evaluate(X.T, U.T)[1].T + rng.normal(0.0, 1.0, (N, m)) * np.sqrt(np.diag(R))
    return sysm, nm, Y, U


def timed(fn, N):
    out = np.empty(N)
    for k in range(N):
        t0 = time.perf_counter()
        fn(k)
        out[k] = time.perf_counter() - t0
    return out


def make_peer(sysm, nm, chi0, P0):
    from filterpy.kalman import ExtendedKalmanFilter as FilterpyEKF

    class Peer(FilterpyEKF):
        inputs = (np.zeros(2), np.zeros(2))     # at the start and the end of the interval
        f = None            # f(x) at the current x where the caller has it, else computed

        def predict_x(self, u=0):
            u0, u1 = self.inputs
            fun = sysm.derivatives
            k1 = fun(self.x, u0) if self.f is None else self.f
            k2 = fun(self.x + 0.5 * T * k1, 0.5 * (u0 + u1))
            k3 = fun(self.x + 0.5 * T * k2, 0.5 * (u0 + u1))
            k4 = fun(self.x + T * k3, u1)
            self.x = self.x + T / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    peer = Peer(dim_x=sysm.n, dim_z=sysm.m)
    peer.x, peer.P, peer.R, peer.Q = chi0.copy(), P0.copy(), nm.R.copy(), T * T * nm.Q
    return peer


def peer_step(peer, sysm, y, u, u_prev, forward=True, lean=False):
    def jac(x, u):
        lin = sysm.linearise(x, u) if forward else None
        return lin or complex_step(lambda c: sysm.evaluate(c, u.astype(c.dtype)), x)
    if u_prev is not None:
        (f, _), (F, _) = jac(peer.x, u_prev)
        TF = T * F
        peer.F = np.eye(sysm.n) + TF @ (np.eye(sysm.n) + TF / 2 @ (np.eye(sysm.n) + TF / 3 @ (np.eye(sysm.n) + TF / 4)))
        peer.inputs = (u_prev, u)
        peer.f = f if lean else None
        peer.predict()
    (_, h), (_, H) = jac(peer.x, u)
    peer.update(y, HJacobian=lambda x: H, Hx=(lambda x: h) if lean else (lambda x: sysm.evaluate(x, u)[1]))


def run_case(label, adapted, sensors, N):
    sysm, nm, Y, U = problem(adapted, sensors, N)
    chi0 = sysm.initial_state(18.0)
    P0 = np.eye(sysm.n) * 0.01
    opts = EKFOptions(T=T, correlation='none')
    ours = ExtendedKalmanFilter(sysm, nm, chi0, P0, opts)
    ref = ExtendedKalmanFilter(sysm, nm, chi0, P0, EKFOptions(T=T, correlation='none', backend='reference'))
    cs = ExtendedKalmanFilter(sysm, nm, chi0, P0, EKFOptions(T=T, correlation='none', jacobian='complex_step'))
    block = ExtendedKalmanFilter(sysm, nm, chi0, P0, opts)
    block.run(Y[:2], U[:2])
    block.reset()
    peer = make_peer(sysm, nm, chi0, P0)
    # warm-up (compilation is cached on disk, but the first call still loads it)
    ExtendedKalmanFilter(sysm, nm, chi0, P0, opts).step(Y[0], U[0])

    est_ours = np.empty((N, sysm.n))
    est_peer = np.empty((N, sysm.n))

    def step_ours(k):
        ours.step(Y[k], U[k])
        est_ours[k] = ours.chi

    def step_peer(k):
        peer_step(peer, sysm, Y[k], U[k], U[k - 1] if k else None)
        est_peer[k] = peer.x

    t_api = timed(step_ours, N)
    t_peer = timed(step_peer, N)
    peer_lean = make_peer(sysm, nm, chi0, P0)
    est_lean = np.empty((N, sysm.n))

    def step_lean(k):
        peer_step(peer_lean, sysm, Y[k], U[k], U[k - 1] if k else None, lean=True)
        est_lean[k] = peer_lean.x

    t_lean = timed(step_lean, N)
    peer_cs = make_peer(sysm, nm, chi0, P0)
    t_peer_cs = timed(lambda k: peer_step(peer_cs, sysm, Y[k], U[k], U[k - 1] if k else None, forward=False), N)
    t_ref = timed(lambda k: ref.step(Y[k], U[k]), min(N, 500))
    t_cs = timed(lambda k: cs.step(Y[k], U[k]), N)
    runs = []
    for _ in range(BLOCK_RUNS):
        block.reset()
        t0 = time.perf_counter()
        block.run(Y, U)
        runs.append((time.perf_counter() - t0) / N)
    t_block = np.array(runs)            # per run: the mean per sample, output arrays included
    constants = ours._compiled_constants()
    chi, P = ours.chi.copy(), ours.P.copy()
    out = step_buffers(sysm.n, sysm.m)
    used = np.ones(sysm.m, bool)
    W = np.ascontiguousarray(wheel_inputs(U[:, 1]).T)          # the kernel's wheel inputs per sample
    t_kernel = timed(lambda k: compiled.ekf_step_into(*out, chi, P, Y[k], U[k, 0], W[k], Y[k - 1], used,
                                                      U[k - 1, 0], W[k - 1], k > 0, *constants), N)
    scale = np.maximum(np.abs(est_peer), 1.0)
    err = float(max(np.max(np.abs(est_ours - est) / scale) for est in (est_peer, est_lean)))
    err_block = float(np.max(np.abs(block.chi - ours.chi) / np.maximum(np.abs(ours.chi), 1.0)))
    if err_block > 1e-12:
        raise SystemExit(f'ExtendedKalmanFilter.run differs from step by {err_block:.2e}')
    return label, {'kernel': t_kernel, 'api': t_api, 'block': t_block, 'api-cs': t_cs, 'reference': t_ref,
                   'filterpy': t_peer, 'filterpy-lean': t_lean, 'filterpy-cs': t_peer_cs}, err, ours.jacobians


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=2000)
    args = ap.parse_args(argv)
    print(f'machine: {describe()}')
    print(f'{args.steps} samples per case, T = {T} s; times per sample in microseconds\n')
    print(f'{"case":40s} {"path":14s} {"median":>8s} {"p90":>8s} {"peer/ours":>10s} {"lean/ours":>10s} '
          f'{"x real time":>12s}')
    for label, adapted, sensors in CASES:
        label, times, err, jacobians = run_case(label, adapted, sensors, args.steps)
        peer_med, lean_med = np.median(times['filterpy']), np.median(times['filterpy-lean'])
        for path, t in times.items():
            med, p90 = np.median(t) * 1e6, np.percentile(t, 90) * 1e6
            print(f'{label:40s} {path:14s} {med:8.1f} {p90:8.1f} {peer_med * 1e6 / med:10.2f} '
                  f'{lean_med * 1e6 / med:10.2f} {T / (med * 1e-6):12.0f}')
        ok = err < 1e-9
        print(f'{"":40s} estimates vs filterpy (both): max relative difference {err:.2e} '
              f'({"agree" if ok else "DIFFER"}); our Jacobians: {jacobians}\n')
        if not ok:
            raise SystemExit('estimates differ from the peer where the formulations coincide')


if __name__ == '__main__':
    main()
