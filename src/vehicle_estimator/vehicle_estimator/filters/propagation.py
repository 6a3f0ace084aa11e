"""The state over one sample: chi(t_k) -> chi(t_k+1) under the model f, and its transition matrix.

One rule for the filter (``compiled.ekf_step``, ``ekf.ExtendedKalmanFilter.predict``) and for the
identification of the noise matrices (``identification.qrs.ekf_residuals``), so that the model
error omega_k that Q and S describe is the error of the very propagation the filter runs:

    chi_k+1 = phi(chi_k; u(t), t_k <= t <= t_k+1) + T omega_k

* ``RK4`` (the default): classical Runge-Kutta; with ``INTERVAL`` inputs the steer and wheel
  speed are linear between the two samples (the stages see u_k, the mean, u_k+1), so the model
  is not driven T/2 late; with ``HELD`` inputs u_k is held over the sample. The transition matrix
  is the fourth-order Taylor series of e^(h F) per sub-step, F = df/dchi at chi_k: for a linear
  model that is exactly the Jacobian of the RK4 map, so the covariance is propagated with the
  damping of the state's own propagation.
* ``EULER``: eq. (21), chi_k + T f (with ``INTERVAL`` inputs f is taken at the mean input of
  the (sub-)step); its transition matrix is I + T F.

The sample is split into ``nsub`` equal sub-steps where T times the stiffness of F is large
(``substeps``: low speed makes the tyre lag stiff).
"""
from __future__ import annotations

import numpy as np

from .._numba_cache import njit
from ..model.kernel import system_eval
from ..model.system import full_inputs
from ._linalg import matmul

EULER, RK4 = range(2)
HELD, INTERVAL = range(2)
METHODS = {'euler': EULER, 'rk4': RK4}
INPUTS = {'held': HELD, 'interval': INTERVAL}


def name(options) -> str:
    """The rule of ``options`` (an ``EKFOptions``) as noise files record it: 'rk4/interval', ..."""
    return f'{options.discretisation}/{options.inputs}'


@njit(cache=True)
def substeps(F, T, max_step_rho, max_sub):
    """Sub-steps for T: T rho / nsub <= ``max_step_rho``, with rho = 2 max |F_ii| (within about
    30 % of the spectral radius on this model, at a fraction of the cost of an eigenvalue solve),
    or max sqrt|F_ij F_ji| where larger: the frequency of a stiff spring (a near-rigid roll, which
    the diagonal does not show: phi' = p, p' = -K/I phi)."""
    rho, pair = 0.0, 0.0
    n = F.shape[0]
    for i in range(n):
        rho = max(rho, 2.0 * abs(F[i, i]))
        for j in range(i + 1, n):
            pair = max(pair, abs(F[i, j] * F[j, i]))
    rho = max(rho, np.sqrt(pair))
    if not np.isfinite(rho):
        return 1
    return int(min(max_sub, max(1.0, np.ceil(T * rho / max_step_rho))))


@njit(cache=True)
def _f(chi, s0, w0, s1, w1, frac, eta_base, adapted, opt, sens, cd, yc, t4):
    """f at ``chi`` with the inputs a fraction ``frac`` of the way from (s0, w0) to (s1, w1), into
    ``cd`` (``w`` the wheel-speed inputs, ``kernel.N_W``)."""
    system_eval(chi, s0 + frac * (s1 - s0), w0 + frac * (w1 - w0), eta_base, adapted, opt, sens, cd, yc,
                t4[0], t4[1], t4[2], t4[3])
    return cd


@njit(cache=True)
def propagate_state(chi, f0, s0, w0, s1, w1, T, nsub, method, inputs, eta_base, adapted, opt, sens):
    """phi: chi (n,) at t_k to t_k + T with the inputs (s0, w0) at t_k and (s1, w1) at t_k + T
    (steer, wheel speed); ``f0`` = f(chi, s0, w0), which the caller has from its linearisation."""
    n = chi.size
    x = chi.copy()
    if inputs == HELD:
        s1, w1 = s0, w0
    h = T / nsub
    cd = np.empty(n)
    yc = np.empty(sens.shape[0])
    t4 = np.empty((4, 4))
    xs = np.empty(n)
    acc = np.empty(n)
    for s in range(nsub):
        a = s / nsub
        if method == EULER:
            if inputs == HELD and s == 0:
                k = f0
            else:
                k = _f(x, s0, w0, s1, w1, a + 0.5 / nsub if inputs == INTERVAL else 0.0, eta_base, adapted, opt,
                       sens, cd, yc, t4)
            for i in range(n):
                x[i] += h * k[i]
            continue
        k1 = f0 if s == 0 else _f(x, s0, w0, s1, w1, a, eta_base, adapted, opt, sens, cd, yc, t4)
        for i in range(n):
            acc[i] = k1[i]
            xs[i] = x[i] + 0.5 * h * k1[i]
        k = _f(xs, s0, w0, s1, w1, a + 0.5 / nsub, eta_base, adapted, opt, sens, cd, yc, t4)
        for i in range(n):
            acc[i] += 2.0 * k[i]
            xs[i] = x[i] + 0.5 * h * k[i]
        k = _f(xs, s0, w0, s1, w1, a + 0.5 / nsub, eta_base, adapted, opt, sens, cd, yc, t4)
        for i in range(n):
            acc[i] += 2.0 * k[i]
            xs[i] = x[i] + h * k[i]
        k = _f(xs, s0, w0, s1, w1, a + 1.0 / nsub, eta_base, adapted, opt, sens, cd, yc, t4)
        for i in range(n):
            x[i] += h / 6.0 * (acc[i] + k[i])
    return x


@njit(cache=True)
def transition(F, T, nsub, method):
    """The transition matrix of ``propagate_state`` over T with F = df/dchi at its start:
    (I + h F)^nsub for Euler, (sum_{j<=4} (h F)^j / j!)^nsub for RK4 (h = T / nsub)."""
    n = F.shape[0]
    h = T / nsub
    hF = h * F
    if method == EULER:
        step = hF.copy()
    else:                                   # Horner: hF (I + hF/2 (I + hF/3 (I + hF/4)))
        step = hF / 4.0
        for d in (3.0, 2.0, 1.0):
            for i in range(n):
                step[i, i] += 1.0
            step = matmul(hF, step) / d
    for i in range(n):
        step[i, i] += 1.0
    Phi = step
    for _ in range(nsub - 1):
        Phi = matmul(step, Phi)
    return Phi


def simulate(system, chi0: np.ndarray, inputs: np.ndarray, options, noise=None) -> np.ndarray:
    """The states (N, n) at the sample times of ``inputs`` (N, 2 or N_INPUTS) from ``chi0``, propagated by the
    filter's rule (``options``: an ``EKFOptions``) on an ``ObserverSystem``: the model run open
    loop. ``noise`` (N, n), if given, is added as T omega_k to each step, as the filter assumes."""
    from .compiled import linearise, tape_argument    # compiled imports this module
    rule = (options.T, METHODS[options.discretisation], INPUTS[options.inputs])
    tape = tape_argument(system, 'forward')
    args = (system.eta, system.adapted_index, system.opt, system.sens)
    inputs = np.ascontiguousarray(full_inputs(np.asarray(inputs, dtype=float).T).T)
    X = np.empty((len(inputs), system.n))
    chi = np.array(chi0, dtype=float)
    for k in range(len(inputs)):
        X[k] = chi
        if k + 1 == len(inputs):
            break
        s0, w0, s1, w1 = inputs[k, 0], inputs[k, 1:], inputs[k + 1, 0], inputs[k + 1, 1:]
        f, _, F, *_ = linearise(chi, s0, w0, *args, tape)
        nsub = substeps(F, rule[0], options.max_step_rho, options.max_substeps)
        chi = propagate_state(chi, f, s0, w0, s1, w1, rule[0], nsub, rule[1], rule[2], *args)
        if noise is not None:
            chi = chi + rule[0] * noise[k]
    return X
