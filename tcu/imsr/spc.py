"""Subspace predictor (eq. A4-A7) in incremental form (eq. 12-13).

From input/output records ``u (N x m)``, ``y (N x l)`` with past horizon ``p`` and
future horizon ``f``, on the increments ``du(k) = u(k) - u(k-1)``, ``dy`` likewise::

    W_p(k) = [dy(k-p+1..k); du(k-p..k-1)],  U_f(k) = du(k..k+f-1),
    Y_f(k) = dy(k+1..k+f)
    Y_f = L_w W_p + L_u U_f        (A4, eq. 13)

``[L_w L_u]`` by regularized least squares (A6-A7 with a ridge term ``lambda I``),
row block by row block so that ``L_u`` is causal (``dy(k+i)`` depends on
``du(k..k+i-1)`` only: block lower triangular).

The shipped predictor file and its loader are in :mod:`tcu.predictor`; the excitation
experiment and the fit that make it are the bench's (:mod:`bench.identify`,
:mod:`bench.predictor_fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SubspacePredictor:
    """``dY_f = L_w dW_p + L_u dU_f``."""

    l_w: np.ndarray
    l_u: np.ndarray
    past: int
    future: int
    inputs: int
    outputs: int

    def predict(self, w_p: np.ndarray, du_f: np.ndarray) -> np.ndarray:
        """Future output increments (f*l,) from past data (p*(l+m),) and future input
        increments (f*m,).

        :param w_p: stacked past increments.
        :param du_f: stacked future input increments.
        """
        return self.l_w @ w_p + self.l_u @ du_f


def past_vector(dy: np.ndarray, du: np.ndarray, k: int, past: int) -> np.ndarray:
    """``W_p(k)``: ``dy(k-p+1..k)`` then ``du(k-p..k-1)``, oldest first.

    :param dy: output increments (N x l).
    :param du: input increments (N x m).
    :param k: present sample.
    :param past: past horizon p.
    """
    return np.concatenate([dy[k - past + 1 : k + 1].ravel(), du[k - past : k].ravel()])


def identify(
    u: np.ndarray, y: np.ndarray, past: int, future: int, ridge: float = 1e-6
) -> SubspacePredictor:
    """Identify ``L_w``, ``L_u`` from records (eq. A6-A7, incremental, causal).

    :param u: inputs (N x m).
    :param y: outputs (N x l).
    :param past: past horizon p.
    :param future: future horizon f.
    :param ridge: regularization, relative to the mean diagonal of the normal matrix.
    :raises ValueError: if there are too few samples.
    """
    du, dy = np.diff(u, axis=0), np.diff(y, axis=0)
    n, m = du.shape
    l_out = dy.shape[1]
    ks = range(past, n - future)
    if len(ks) < 2 * (past * (l_out + m) + future * m):
        raise ValueError(f"{n} samples are too few for p={past}, f={future}")
    w_p = np.array([past_vector(dy, du, k, past) for k in ks]).T
    u_f = np.array([du[k : k + future].ravel() for k in ks]).T
    y_f = np.array([dy[k + 1 : k + future + 1].ravel() for k in ks]).T
    nw = w_p.shape[0]
    l_w = np.zeros((future * l_out, nw))
    l_u = np.zeros((future * l_out, future * m))
    for i in range(future):
        z = np.vstack([w_p, u_f[: (i + 1) * m]])  # causal regressors of dy(k+i+1)
        g = z @ z.T
        g += ridge * np.trace(g) / g.shape[0] * np.eye(g.shape[0])
        rows = slice(i * l_out, (i + 1) * l_out)
        coef = np.linalg.solve(g, z @ y_f[rows].T).T
        l_w[rows] = coef[:, :nw]
        l_u[rows, : (i + 1) * m] = coef[:, nw:]
    return SubspacePredictor(l_w, l_u, past, future, m, l_out)


def fit_percent(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Normalized fit per output, ``100 (1 - |y - y_hat| / |y - mean(y)|)``.

    :param measured: (N x l).
    :param predicted: (N x l).
    """
    num = np.linalg.norm(measured - predicted, axis=0)
    den = np.linalg.norm(measured - measured.mean(axis=0), axis=0)
    return np.asarray(100.0 * (1.0 - num / den))
