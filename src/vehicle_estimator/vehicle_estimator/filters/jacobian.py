"""Jacobians of a vector function evaluated on a batch of perturbed points.

Eq. (20) is evaluated numerically. The default is the complex step: with the model written as
analytic functions, df/dx_j = Im f(x + i h e_j) / h has no subtractive cancellation, so its
error is O(h^2) with h = 1e-20, i.e. at rounding level (about 1e-13 relative, see
test/estimator/test_jacobian.py). Central differences, the paper's choice, are kept for
comparison.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

Fn = Callable[[np.ndarray], tuple[np.ndarray, ...]]

COMPLEX_STEP = 1e-20


def complex_step(fn: Fn, x: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Values and Jacobians of every output of ``fn`` at ``x``; ``fn`` maps (n, N) -> tuple of (k, N)."""
    n = x.size
    batch = x[:, None] + 1j * COMPLEX_STEP * np.eye(n)
    outs = fn(batch)
    values = [o[:, 0].real.copy() for o in outs]
    jacs = [o.imag / COMPLEX_STEP for o in outs]
    return values, jacs


def central_difference(fn: Fn, x: np.ndarray, rel_step: float = 1e-6) -> tuple[list[np.ndarray], list[np.ndarray]]:
    n = x.size
    step = rel_step * np.maximum(1.0, np.abs(x))
    E = np.eye(n) * step
    batch = np.concatenate([x[:, None], x[:, None] + E, x[:, None] - E], axis=1)
    outs = fn(batch)
    values = [o[:, 0].copy() for o in outs]
    jacs = [(o[:, 1:n + 1] - o[:, n + 1:]) / (2.0 * step) for o in outs]
    return values, jacs


METHODS: dict[str, Callable[..., tuple[list[np.ndarray], list[np.ndarray]]]] = {
    'complex_step': complex_step,
    'central_difference': central_difference,
}
