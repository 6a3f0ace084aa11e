"""The EKF sample of ``ekf.py`` as one compiled function (the fast path of issue 8).

``ExtendedKalmanFilter`` runs this when its options allow (forward-mode or complex-step
Jacobians); the Python methods ``predict``/``update`` of ``ekf.py`` are the readable reference,
and ``test/estimator/test_compiled.py`` holds the two to the same numbers. The model is not
repeated here: both call ``model.kernel``, and the propagation over a sample is
``propagation.py``'s, which the identification of the noise matrices uses too.
"""
from __future__ import annotations

import numpy as np

from .._numba_cache import njit
from ..model.kernel import system_eval
from ..model.tape import tape_linearise
from ._arguments import out_views, unpack_constants
from ._linalg import cho_solve, cholesky, gather, matmul, sandwich
from .propagation import propagate_state, substeps, transition
from .jacobian import COMPLEX_STEP
from ..model.observer import N_BASE_STATES

# status codes of ekf_step / health
OK, INNOVATION_NOT_PD, NON_FINITE, NON_POSITIVE_VARIANCE, EXPLODED, OUT_OF_BOUNDS, P_NOT_PD = range(7)
CORR_NONE, CORR_FULL, CORR_PAPER = range(3)


@njit(cache=True)
def complex_columns(chi, steer, w, eta_base, adapted, opt, sens):
    """The model at chi + i h e_j for every state j (complex step): chidot (n, n), y (m, n) and
    the tyre rows Fz, alpha, Ftx, Fty (4, 4, n), column j for perturbation j."""
    n = chi.size
    m = sens.shape[0]
    cols_f = np.empty((n, n), np.complex128)
    cols_y = np.empty((m, n), np.complex128)
    cols_t = np.empty((4, 4, n), np.complex128)
    c = np.empty(n, np.complex128)
    cd = np.empty(n, np.complex128)
    yc = np.empty(m, np.complex128)
    t4 = np.empty((4, 4), np.complex128)
    for j in range(n):
        for i in range(n):
            c[i] = chi[i]
        c[j] += 1j * COMPLEX_STEP
        system_eval(c, steer, w, eta_base, adapted, opt, sens, cd, yc, t4[0], t4[1], t4[2], t4[3])
        cols_f[:, j] = cd
        cols_y[:, j] = yc
        cols_t[:, :, j] = t4
    return cols_f, cols_y, cols_t


#: the ``tape`` argument that selects the complex step (``Tape.args()`` selects forward mode)
NO_TAPE = (np.empty((0, 7), np.int64), np.empty(0), np.empty((0, 3), np.int64), np.empty(0, np.int64), 0, np.empty(0),
           np.empty((0, 0)), 0)


def tape_argument(system, jacobian: str = 'forward', native: str = 'auto') -> tuple:
    """The ``tape`` argument of the compiled functions for ``EKFOptions.jacobian`` and ``.native``."""
    if jacobian != 'forward':
        return NO_TAPE
    return (system.tape if native == 'auto' else system.recorded_tape).args()


@njit(cache=True, inline='always')
def linearise(chi, steer, w, eta_base, adapted, opt, sens, tape):
    """f, h and their Jacobians F, H (20) at ``chi``, with the vertical loads Fz, dFz/dchi and
    the (SAE) slip angles from the same pass: forward mode on ``tape`` (``model/tape.py``), or
    the complex step where no tape is given or the sample leaves the tape's recorded branch."""
    code, const, outputs, cols, start, V, D, native = tape
    if code.shape[0] > 0:
        f, y, F, H, Fz, JFz, alpha, ok = tape_linearise(code, const, outputs, cols, start, V, D, native, chi, steer,
                                                        w, eta_base)
        if ok:
            return f, y, F, H, Fz, JFz, alpha
    cols_f, cols_y, cols_t = complex_columns(chi, steer, w, eta_base, adapted, opt, sens)
    return (cols_f[:, 0].real.copy(), cols_y[:, 0].real.copy(), cols_f.imag / COMPLEX_STEP,
            cols_y.imag / COMPLEX_STEP, cols_t[0, :, 0].real.copy(), cols_t[0].imag / COMPLEX_STEP,
            cols_t[1, :, 0].real.copy())


@njit(cache=True)
def health(chi, P, lower, upper, p_max):
    """(status, index) of the checks of ``ExtendedKalmanFilter._health``."""
    n = chi.size
    for i in range(n):
        if not np.isfinite(chi[i]):
            return NON_FINITE, i
        for j in range(n):
            if not np.isfinite(P[i, j]):
                return NON_FINITE, i
    for i in range(n):
        if P[i, i] <= 0.0:
            return NON_POSITIVE_VARIANCE, i
    for i in range(n):
        if P[i, i] > p_max:
            return EXPLODED, i
    for i in range(n):
        if chi[i] < lower[i] or chi[i] > upper[i]:
            return OUT_OF_BOUNDS, i
    if not cholesky(P)[1]:
        return P_NOT_PD, 0
    return OK, 0


@njit(cache=True)
def load_statistics(Fz, J, alpha_sae, P):
    """Vertical loads (9), their first-order standard deviations from P (J = dFz/dchi), and the
    slip angles (REP-103 sign)."""
    alpha = -alpha_sae
    n = P.shape[0]
    std = np.empty(4)
    for i in range(4):
        v = 0.0
        for a in range(n):
            Pa = 0.0
            for b in range(n):
                Pa += P[a, b] * J[i, b]
            v += J[i, a] * Pa
        std[i] = np.sqrt(max(v, 0.0))
    return Fz, std, alpha


@njit(cache=True)
def decorrelation(Q, Rv, Sv):
    """S R^-1 and Q - S R^-1 S^T of the decorrelated form (18) for the sensors used."""
    Lr, _ = cholesky(Rv)
    SRinv = cho_solve(Lr, Sv.T.copy()).T
    return SRinv, Q - matmul(SRinv, Sv.T.copy())


@njit(cache=True)
def _propagation(chi, P, prev_y, prev_used, prev_steer, prev_w, steer, w, eta_base, adapted, opt, sens, Q, R, S, T,
                 frozen, corr_mode, max_step_rho, max_sub, SRinv_all, Qdec_all, method, input_rule, tape):
    """(18) from the previous sample to this one (``propagation.propagate_state``) with the
    decorrelation of S for the previous sample's used sensors (Gelb 1974):

        chi_k(-) = phi(chi_k-1(+)) + T S R^-1 [y_k-1 - h(chi_k-1(+))]           (correlation 'full')
        P_k(-)   = Phi_d P Phi_d^T + T^2 (Q - S R^-1 S^T),  Phi_d = Phi - T S R^-1 H

    the discrete form of G = F - S R^-1 H; frozen states get no correction and no noise.
    Returns (chi_k(-), P_k(-), Phi_d): the smoother (``smoother.py``) needs the transition of P."""
    n = chi.size
    m = prev_y.size
    f, y_post, F, H, _, _, _ = linearise(chi, prev_steer, prev_w, eta_base, adapted, opt, sens, tape)
    nsub = substeps(F, T, max_step_rho, max_sub)
    x = propagate_state(chi, f, prev_steer, prev_w, steer, w, T, nsub, method, input_rule, eta_base, adapted, opt,
                        sens)
    Phi = transition(F, T, nsub, method)
    Qc = Q
    nprev = 0
    for j in range(m):
        if prev_used[j]:
            nprev += 1
    if corr_mode != CORR_NONE and nprev > 0:
        all_n = np.arange(n)
        if nprev == m:                      # every sensor: S R^-1 and Q - S R^-1 S^T are constants
            SRinv, Qc, Hu, idx = SRinv_all, Qdec_all, H, np.arange(m)
        else:
            idx = np.flatnonzero(prev_used)
            SRinv, Qc = decorrelation(Q, gather(R, idx, idx), gather(S, all_n, idx))
            for i in range(n):
                if frozen[i]:
                    SRinv[i, :] = 0.0
            Hu = gather(H, idx, all_n)
        Phi -= T * matmul(SRinv, Hu)
        if corr_mode == CORR_FULL:
            for i in range(n):
                for a in range(nprev):
                    x[i] += T * SRinv[i, a] * (prev_y[idx[a]] - y_post[idx[a]])
    P = sandwich(Phi, P)
    for i in range(n):
        for j in range(i + 1):
            if not (frozen[i] or frozen[j]):
                v = T * T * 0.5 * (Qc[i, j] + Qc[j, i])
                P[i, j] += v
                if i != j:
                    P[j, i] += v
    return x, P, Phi


@njit(cache=True, inline='always')
def clip_parameters(chi, plo, phi):
    """The parameter states held inside their bounds (in place)."""
    for i in range(N_BASE_STATES, chi.size):
        chi[i] = min(max(chi[i], plo[i - N_BASE_STATES]), phi[i - N_BASE_STATES])


@njit(cache=True)
def screen_readings(y, limits):
    """The readings with those beyond ``limits`` (the sensors' physical range) set to NaN, as
    ``ExtendedKalmanFilter._in_range``; and the counts (non-finite, out of range), a reading out of
    range counting as non-finite once skipped."""
    y = y.copy()
    n_out = 0
    n_nonfinite = 0
    for j in range(y.size):
        if abs(y[j]) > limits[j]:
            y[j] = np.nan
            n_out += 1
        if not np.isfinite(y[j]):
            n_nonfinite += 1
    return y, n_nonfinite, n_out


@njit(cache=True)
def innovation_covariance(H, P, R):
    """H P and the innovation covariance H P H^T + R of every sensor (19)."""
    HP = matmul(H, P)
    m, n = H.shape
    Sall = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            v = R[i, j]
            for a in range(n):
                v += HP[i, a] * H[j, a]
            Sall[i, j] = v
            Sall[j, i] = v
    return HP, Sall


@njit(cache=True)
def gate_readings(y, y_pred, Sall, gate):
    """(used, rejected): a finite reading is used where its own NIS is within ``gate`` (<= 0: no gate)."""
    m = y.size
    used = np.zeros(m, np.bool_)
    rejected = np.zeros(m, np.bool_)
    for j in range(m):
        if np.isfinite(y[j]):
            e = y[j] - y_pred[j]
            if gate <= 0.0 or e * e / Sall[j, j] <= gate:
                used[j] = True
            else:
                rejected[j] = True
    return used, rejected


@njit(cache=True)
def correction(chi, P, y, y_pred, H, HP, R, Sall, used, frozen):
    """The correction (19) with the used readings, Joseph form: chi + K e, (I - K H) P (I - K H)^T
    + K R K^T with K = P H^T S^-1; frozen states get no gain. Returns (chi, P, innovation, nis,
    logdet, ok): logdet = log det S of the used readings (the innovation likelihood's); ok is False
    where S is not positive definite (chi and P then unchanged)."""
    n, m = chi.size, y.size
    innov = np.full(m, np.nan)
    idx = np.flatnonzero(used)
    nused = idx.size
    if nused == m:                          # every sensor (the common case): nothing to gather
        Hv, Rv, Sv, HPv = H, R, Sall, HP
    else:
        all_n = np.arange(n)
        Hv, HPv = gather(H, idx, all_n), gather(HP, idx, all_n)
        Rv, Sv = gather(R, idx, idx), gather(Sall, idx, idx)
    ev = np.empty(nused)
    for a in range(nused):
        ev[a] = y[idx[a]] - y_pred[idx[a]]
        innov[idx[a]] = ev[a]
    Ls, ok = cholesky(Sv)
    if not ok:
        return chi, P, innov, 0.0, 0.0, False
    logdet = 0.0
    for a in range(nused):
        logdet += 2.0 * np.log(Ls[a, a])
    K = cho_solve(Ls, HPv).T                # P H^T S^-1
    for i in range(n):
        for a in range(nused):
            if frozen[i]:
                K[i, a] = 0.0
            chi[i] += K[i, a] * ev[a]
    IKH = matmul(K, Hv)
    for i in range(n):
        for j in range(n):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    P = sandwich(IKH, P) + sandwich(K, Rv)
    sol = cho_solve(Ls, ev.reshape(nused, 1))
    nis = 0.0
    for a in range(nused):
        nis += ev[a] * sol[a, 0]
    return chi, P, innov, nis, logdet, True


@njit(cache=True)
def ekf_step(chi, P, y, steer, w, prev_y, prev_used, prev_steer, prev_w, propagate, eta_base, adapted, opt, sens,
             Q, R, S, T, frozen, plo, phi, lower, upper, corr_mode, gate, max_step_rho, max_sub, p_max, limits,
             SRinv_all, Qdec_all, method, input_rule, tape, check_prior=True):
    """One sample k: propagation (18) from the previous sample (chi, P = chi_k-1(+), P_k-1(+) with
    the readings ``prev_y``, ``prev_used`` and inputs ``prev_steer``, ``prev_w`` of sample k-1;
    skipped where ``propagate`` is False: the first sample, or after a reset), then the
    correction (19) with ``y``, as ``ExtendedKalmanFilter.predict`` and ``update``. Readings
    beyond ``limits`` are skipped first. ``SRinv_all``, ``Qdec_all``: ``decorrelation`` for all
    sensors (the common case, computed once). ``check_prior=False`` skips the health check of
    (chi, P), for a caller that has just had them from a healthy sample.

    Returns (chi_k(+), P_k(+), y_pred, innovation, S_all, used, rejected, nis, status, index,
    loads, counts, prior, logdet); ``loads`` (3, 4) = Fz, Fz_std, alpha at chi_k(+), P_k(+) (NaN
    where the sample failed); ``counts`` = (used, rejected, non-finite, out of range)
    measurements; ``prior`` = (chi_k(-), P_k(-), Phi_d) of the propagation (Phi_d NaN where none
    was run), for the smoother; ``logdet``: log det of the used readings' innovation covariance
    (0 where none), for the innovation likelihood."""
    m = y.size
    chi = chi.copy()
    P = P.copy()
    st, ix = health(chi, P, lower, upper, p_max) if check_prior else (OK, 0)
    loads = np.full((3, 4), np.nan)
    y, n_nonfinite, n_out = screen_readings(y, limits)
    counts = (0, 0, n_nonfinite, n_out)
    Phi = np.full((chi.size, chi.size), np.nan)
    if st == OK and propagate:
        chi, P, Phi = _propagation(chi, P, prev_y, prev_used, prev_steer, prev_w, steer, w, eta_base, adapted, opt,
                                   sens, Q, R, S, T, frozen, corr_mode, max_step_rho, max_sub, SRinv_all, Qdec_all,
                                   method, input_rule, tape)
        clip_parameters(chi, plo, phi)
        st, ix = health(chi, P, lower, upper, p_max)
    used = np.zeros(m, np.bool_)
    prior = (chi.copy(), P, Phi)
    if st != OK:
        nan = np.full(m, np.nan)
        return (chi, P, nan, nan.copy(), np.full((m, m), np.nan), used, used.copy(), 0.0, st, ix, loads, counts,
                prior, 0.0)

    _, y_pred, _, H, _, _, _ = linearise(chi, steer, w, eta_base, adapted, opt, sens, tape)
    HP, Sall = innovation_covariance(H, P, R)
    used, rejected = gate_readings(y, y_pred, Sall, gate)
    nused = int(used.sum())
    counts = (nused, m - nused - n_nonfinite, n_nonfinite, n_out)
    innov, nis, logdet = np.full(m, np.nan), 0.0, 0.0
    if nused > 0:
        chi, P, innov, nis, logdet, ok = correction(chi, P, y, y_pred, H, HP, R, Sall, used, frozen)
        if not ok:
            return chi, P, y_pred, innov, Sall, used, rejected, 0.0, INNOVATION_NOT_PD, 0, loads, counts, prior, 0.0
        clip_parameters(chi, plo, phi)
    st, ix = health(chi, P, lower, upper, p_max)
    if st == OK:                            # the tyre loads at chi_k(+), with their std from P_k(+)
        _, _, _, _, Fz, JFz, alpha = linearise(chi, steer, w, eta_base, adapted, opt, sens, tape)
        loads[0], loads[1], loads[2] = load_statistics(Fz, JFz, alpha, P)
    return chi, P, y_pred, innov, Sall, used, rejected, nis, st, ix, loads, counts, prior, logdet


@njit(cache=True)
def ekf_step_into(F, B, chi, P, y, steer, w, prev_y, prev_used, prev_steer, prev_w, propagate, C, I):
    """``ekf_step`` for a caller in Python, with its constants packed (``_arguments.pack_constants``):
    its arrays are written into the buffers F, B (``step_buffers``, parts as ``out_views``) and only
    (nis, status, index, counts) are returned, because numba makes a new Python object for every
    array it returns (~0.35 us each, 10 of them: a quarter of a sample)."""
    X, PP, Yv, Sb, UR, L = out_views(F, B, chi.size, y.size)
    c, Pn, yp, e, Sall, u, rj, nis, st, ix, ld, counts, _, _ = ekf_step(chi, P, y, steer, w, prev_y, prev_used,
                                                                        prev_steer, prev_w, propagate,
                                                                        *unpack_constants(C, I))
    X[:] = c
    PP[:] = Pn
    Yv[0], Yv[1], UR[0], UR[1] = yp, e, u, rj
    Sb[:] = Sall
    L[:] = ld
    return nis, st, ix, counts


@njit(cache=True)
def ekf_run(chi, P, Y, steer, w, k0, steps0, good_every, out, prev_y, prev_used, prev_steer, prev_w, propagate, C, I):
    """``ekf_step`` over the rows ``k0:`` of ``Y`` while every sample is healthy, writing row k
    of the arrays ``out`` = (chi_post (N, n), P_post (N, n, n), y_pred, innovation, S_diag,
    used, rejected (N, m), nis (N,), Fz, Fz_std, alpha (N, 4), logdet (N,), chi_prior (N, n),
    P_prior, Phi_d (N, n, n)); the last three only where they have N rows (else 0: not kept,
    ``ekf.Priors``); ``C``, ``I``: the constants
    (``_arguments.pack_constants``); ``prev_*``, ``propagate``: the sample before row k0, as
    for ``ekf_step`` (the rows after take their previous sample from ``Y`` and ``out``).

    Stops *before* the first sample whose status is not OK and returns its index (N if none),
    so that the caller replays that sample through the Python path, which handles the reset.
    Returns (k_stop, chi, P, good_chi, good_P, good_set); ``good_*``: the last-good state the
    Python path keeps every ``good_every`` steps (``steps0``: steps before row k0)."""
    chi_post, P_post, y_pred, innov, S_diag, used, rejected, nis, Fz, Fz_std, alpha, logdet, chi_pr, P_pr, Phi_d = out
    keep_prior = chi_pr.shape[0] == Y.shape[0]
    # named, not *constants in the call below: that builds the call's tuple in every iteration,
    # 0.1-0.3 us a sample (measured)
    (eta_base, adapted, opt, sens, Q, R, S, T, frozen, plo, phi, lower, upper, corr_mode, gate, max_step_rho, max_sub,
     p_max, limits, SRinv_all, Qdec_all, method, input_rule, tape) = unpack_constants(C, I)
    N, m = Y.shape
    good_chi = chi.copy()
    good_P = P.copy()
    good_set = False
    for k in range(k0, N):
        if k > k0:
            prev_y, prev_used, prev_steer, prev_w, propagate = Y[k - 1], used[k - 1], steer[k - 1], w[k - 1], True
        c, Pn, yp, e, Sall, u, rj, v, st, _, ld, _, prior, ld_S = ekf_step(
            chi, P, Y[k], steer[k], w[k], prev_y, prev_used, prev_steer, prev_w, propagate, eta_base, adapted, opt,
            sens, Q, R, S, T, frozen, plo, phi, lower, upper, corr_mode, gate, max_step_rho, max_sub, p_max, limits,
            SRinv_all, Qdec_all, method, input_rule, tape, k == k0)
        if st != OK:
            return k, chi, P, good_chi, good_P, good_set
        chi, P = c, Pn
        if (steps0 + k - k0) % good_every == 0:
            good_chi, good_P, good_set = chi.copy(), P.copy(), True
        chi_post[k] = c
        P_post[k] = Pn
        y_pred[k] = yp
        innov[k] = e
        for j in range(m):
            S_diag[k, j] = Sall[j, j]
        used[k] = u
        rejected[k] = rj
        nis[k] = v
        Fz[k] = ld[0]
        Fz_std[k] = ld[1]
        alpha[k] = ld[2]
        logdet[k] = ld_S
        if keep_prior:
            chi_pr[k], P_pr[k], Phi_d[k] = prior
    return N, chi, P, good_chi, good_P, good_set


@njit(cache=True)
def model_errors(chi, inputs, T, method, input_rule, max_step_rho, max_sub, eta_base, adapted, opt, sens, tape):
    """omega_k = (chi_k+1 - phi(chi_k)) / T along a trajectory ``chi`` (N, n) with ``inputs``
    (N, N_INPUTS): (N - 1, n), with the propagation ``ekf_step`` runs (``propagation.propagate_state``,
    its sub-steps by ``substeps`` at each state of the trajectory)."""
    N, n = chi.shape
    out = np.empty((N - 1, n))
    for k in range(N - 1):
        c = chi[k].copy()
        w0, w1 = inputs[k, 1:].copy(), inputs[k + 1, 1:].copy()
        f, _, F, _, _, _, _ = linearise(c, inputs[k, 0], w0, eta_base, adapted, opt, sens, tape)
        nsub = substeps(F, T, max_step_rho, max_sub)
        x = propagate_state(c, f, inputs[k, 0], w0, inputs[k + 1, 0], w1, T, nsub, method,
                            input_rule, eta_base, adapted, opt, sens)
        for i in range(n):
            out[k, i] = (chi[k + 1, i] - x[i]) / T
    return out


@njit(cache=True)
def loads(chi, steer, w, P, eta_base, adapted, opt, sens, tape):
    """``load_statistics`` at ``chi``, ``P`` (a sample whose own linearisation is not at hand)."""
    _, _, _, _, Fz, JFz, alpha = linearise(chi, steer, w, eta_base, adapted, opt, sens, tape)
    return load_statistics(Fz, JFz, alpha, P)
