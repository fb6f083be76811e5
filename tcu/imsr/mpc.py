"""Data-driven MPC on the subspace predictor (eq. 14-16) with OSQP.

Decision: the future input increments ``du = dU_f`` (f*m). Outputs over the horizon
(absolute, from the incremental predictor): ``Y = 1 y(k) + S_y (L_w dW_p + L_u du) =
F + G du`` with ``S_y`` the block lower triangular ones (the R matrix of eq. 16).

Cost (eq. 14): ``(Ref - Y)' Q (Ref - Y) + du' La du`` = ``1/2 du' P du + q' du`` with
``P = 2 (G' Q G + La)``, ``q = 2 G' Q (F - Ref)``. Constraints (eq. 15): ``du_min <= du
<= du_max``; ``u_min <= u(k-1) + S_u du <= u_max``; ``y_min <= F + G du <= y_max``
(the jerk-bounding output's limits are its "additional constraints").

The QP's matrices are built once (sparse, for OSQP); each step only ``q``, ``l``,
``u`` change, the solver is warm-started. A QP that is not solved returns ``None`` and
is counted (:attr:`DataDrivenMpc.failures`); the caller falls back to a safe ramp.
Bounds may be given per call (:meth:`DataDrivenMpc.solve`'s ``limits``; the y bounds
also over the whole horizon), as the torque MPC's change with speed and stage
(:mod:`tcu.imsr.torque_mpc`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from tcu.imsr.spc import SubspacePredictor


@dataclass(frozen=True)
class MpcLimits:
    """Per-step bounds (length m for inputs, l for outputs; +-inf allowed)."""

    u_min: np.ndarray
    u_max: np.ndarray
    du_min: np.ndarray
    du_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray


class DataDrivenMpc:
    """The QP of eq. 14-16 on a predictor.

    :param predictor: the subspace predictor.
    :param q_weights: output weights (l,).
    :param r_weights: input-increment weights (m,).
    :param limits: bounds of eq. 15.
    :param eps: OSQP's absolute and relative tolerance.
    :param max_iter: OSQP's iteration limit (a real-time budget: beyond it the QP
        counts as unsolved).
    """

    def __init__(
        self,
        predictor: SubspacePredictor,
        q_weights: np.ndarray,
        r_weights: np.ndarray,
        limits: MpcLimits,
        eps: float = 1e-7,
        max_iter: int = 4000,
    ) -> None:
        pr = predictor
        f, m, lo = pr.future, pr.inputs, pr.outputs
        self.predictor, self.limits = pr, limits
        self.s_y = np.kron(np.tril(np.ones((f, f))), np.eye(lo))
        s_u = np.kron(np.tril(np.ones((f, f))), np.eye(m))
        self.g = self.s_y @ pr.l_u
        self.q_diag = np.tile(np.asarray(q_weights, float), f)
        gq = self.g.T * self.q_diag
        self.p = 2.0 * (gq @ self.g + np.diag(np.tile(np.asarray(r_weights, float), f)))
        self._gq2 = 2.0 * gq
        self.a = np.vstack([np.eye(f * m), s_u, self.g])
        self.failures = 0
        self.solves = 0
        #: OSQP's iterations of the last solve (its cost: each is a few small matrix
        #: products on the factorized KKT system)
        self.last_iterations = 0
        self._solver = osqp.OSQP()
        n = f * m
        self._solver.setup(
            sp.csc_matrix(np.triu(self.p)), np.zeros(n), sp.csc_matrix(self.a),
            -np.ones(self.a.shape[0]), np.ones(self.a.shape[0]),
            verbose=False, warm_starting=True, polishing=False,
            eps_abs=eps, eps_rel=eps, max_iter=max_iter,
        )

    def qp_vectors(
        self, y_now: np.ndarray, w_p: np.ndarray, u_prev: np.ndarray, reference: np.ndarray,
        limits: MpcLimits | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``l``, ``u`` of this step and the free response ``F``.

        :param y_now: present outputs (l,).
        :param w_p: past increments (p*(l+m),).
        :param u_prev: inputs applied last step (m,).
        :param reference: output reference over the horizon (f*l,).
        :param limits: this step's bounds instead of the constructor's; each field per
            step (length m or l, repeated over the horizon) or, for ``y_min`` and
            ``y_max``, over the whole horizon (length f*l).
        """
        f = self.predictor.future
        lim = limits if limits is not None else self.limits
        free = np.tile(y_now, f) + self.s_y @ (self.predictor.l_w @ w_p)
        q = self._gq2 @ (free - reference)
        lower = np.concatenate([np.tile(lim.du_min, f), np.tile(lim.u_min - u_prev, f),
                                self._horizon(lim.y_min) - free])
        upper = np.concatenate([np.tile(lim.du_max, f), np.tile(lim.u_max - u_prev, f),
                                self._horizon(lim.y_max) - free])
        return q, lower, upper, free

    def _horizon(self, bound: np.ndarray) -> np.ndarray:
        b = np.asarray(bound, float)
        return b if b.size == self.predictor.future * self.predictor.outputs else np.tile(
            b, self.predictor.future)

    def solve(
        self, y_now: np.ndarray, w_p: np.ndarray, u_prev: np.ndarray, reference: np.ndarray,
        limits: MpcLimits | None = None,
    ) -> np.ndarray | None:
        """Optimal future increments (f*m,), or ``None`` (counted) if not solved.

        :param y_now: present outputs (l,).
        :param w_p: past increments.
        :param u_prev: inputs applied last step.
        :param reference: output reference over the horizon (f*l,).
        :param limits: this step's bounds (see :meth:`qp_vectors`).
        """
        q, lower, upper, _ = self.qp_vectors(y_now, w_p, u_prev, reference, limits)
        self._solver.update(q=q, l=np.maximum(lower, -1e30), u=np.minimum(upper, 1e30))
        result = self._solver.solve(raise_error=False)  # an unsolved QP is counted, not raised
        self.solves += 1
        self.last_iterations = int(result.info.iter)
        if result.info.status_val not in (1, 2):  # solved, solved inaccurate
            self.failures += 1
            return None
        return np.asarray(result.x)
