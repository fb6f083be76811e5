"""Data-driven MPC on the subspace predictor (eq. 14-16) with OSQP: one always-feasible
QP per sample.

Decision: the future input increments ``du = dU_f`` (f*m) and one slack ``s`` per
bounded output row of the horizon (all f*l rows, or those of ``bounded_outputs``).
Outputs over the horizon (absolute, from the incremental predictor): ``Y = 1 y(k) +
S_y (L_w dW_p + L_u du) = F + G du`` with ``S_y`` the block lower triangular ones (the
R matrix of eq. 16).

Cost (eq. 14, plus the penalty): ``(Ref - Y)' Q (Ref - Y) + du' La du + rho' s + w/2
s's`` = ``1/2 du' P du + q' du + rho' s + w/2 s's`` with ``P = 2 (G' Q G + La)``, ``q
= 2 G' Q (F - Ref)``. Constraints (eq. 15): ``du_min <= du <= du_max`` and ``u_min <=
u(k-1) + S_u du <= u_max`` stay hard; the output bounds are soft, ``y_min - s <= F + G
du <= y_max + s``, ``s >= 0`` (the jerk-bounding output's limits are its "additional
constraints").

Why the output bounds are soft and what ``rho`` must be: the output bounds hold a
prediction, and a prediction can leave them whatever the inputs do (the free
response already outside, an input at its limit), so a hard y bound makes the QP
infeasible exactly when it matters. With the L1 penalty ``rho s`` the QP is feasible
for every right-hand side, and it is *exact*: whenever the hard problem is feasible
and every ``rho_i`` exceeds the magnitude of the hard optimum's Lagrange multiplier of
that output row, the soft optimum is the hard one with ``s = 0`` (the penalty's
subgradient at ``s = 0`` covers the multiplier; a quadratic penalty alone never is
exact, beside the linear one it only speeds up the solver).
A multiplier is the cost saved per unit the bound is moved, in the cost's units per
unit of the (scaled) output, so ``rho`` is in the same units (the torque MPC's
choice and its margin over the multipliers it meets are in
:class:`tcu.imsr_params.TorqueMpcCalibration`).

The hard boxes are made consistent before the solve: the input box of horizon step j
is clipped to what the increments can reach from ``u(k-1)`` in j steps, so an input
outside its box (a limit that moved) is brought back at the fastest allowed rate
instead of making the QP infeasible (inside the box this adds only bounds the
increment limits imply already).

One solve per sample, warm-started from the last solution, within a fixed iteration
budget (``max_iter``, the real-time budget): if OSQP stops at it, its iterate is used,
its first increment clipped to the hard boxes (OSQP's iterates satisfy the constraints
only to its tolerance). Counted (:class:`DataDrivenMpc`): ``solves``,
``slack_active`` (samples whose plan leaves an output bound: the hard problem was
infeasible or its multiplier above ``rho``), ``iteration_limit`` (samples stopped at
the budget) and ``failures`` (OSQP declared the problem infeasible or unbounded, which
it is not, or gave no finite iterate: ``solve`` returns ``None``, the caller falls back
to a safe ramp). Bounds may be given per call (:meth:`DataDrivenMpc.solve`'s
``limits``; the y bounds also over the whole horizon), as the torque MPC's change with
speed and stage (:mod:`tcu.imsr.torque_mpc`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from tcu.imsr.spc import SubspacePredictor

#: OSQP's infinity (larger magnitudes are clipped to it)
_INF = 1e30
#: a bound of this magnitude or more is no bound (callers' infinities, scaled)
_NO_BOUND = 1e20
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_MAX_ITER_REACHED = osqp.SolverStatus.OSQP_MAX_ITER_REACHED


def _empty_box(limits: MpcLimits) -> bool:
    """An input or increment bound with its minimum above its maximum (count_nonzero:
    ``ndarray.any`` costs 4 us a call here, through NumPy's Python layer)."""
    return bool(
        np.count_nonzero(limits.u_min > limits.u_max)
        or np.count_nonzero(limits.du_min > limits.du_max)
    )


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
    """The QP of eq. 14-16 on a predictor, its output bounds soft (module docstring).

    :param predictor: the subspace predictor.
    :param q_weights: output weights (l,).
    :param r_weights: input-increment weights (m,).
    :param limits: bounds of eq. 15.
    :param slack_penalty: ``rho`` of the exact L1 penalty, per output (l,) or one for
        all, cost per unit of the output's bound violation on one horizon step.
    :param slack_weight: ``w`` of a quadratic term ``w/2 s's`` beside it, cost per unit
        squared: it leaves the penalty exact (its gradient at ``s = 0`` is zero) and
        makes the QP strongly convex in ``s``, which OSQP (ADMM) converges on faster.
    :param eps: OSQP's absolute and relative tolerance.
    :param max_iter: OSQP's iteration budget per solve (the real-time budget).
    :param slack_tolerance: a slack above this (output units) counts the sample as
        ``slack_active`` (OSQP meets the bounds to about ``eps`` only).
    :param bounded_outputs: which outputs have bounds (l flags, default all): only
        their rows get constraints and slacks (a smaller QP); a finite bound given for
        another output (magnitude below 1e20) is refused.
    """

    def __init__(
        self,
        predictor: SubspacePredictor,
        q_weights: np.ndarray,
        r_weights: np.ndarray,
        limits: MpcLimits,
        slack_penalty: float | np.ndarray = 1e3,
        slack_weight: float = 0.0,
        eps: float = 1e-7,
        max_iter: int = 4000,
        slack_tolerance: float = 1e-2,
        bounded_outputs: tuple[bool, ...] | None = None,
    ) -> None:
        pr = predictor
        f, m, lo = pr.future, pr.inputs, pr.outputs
        mask = np.ones(lo, bool) if bounded_outputs is None else np.asarray(bounded_outputs, bool)
        if mask.shape != (lo,):
            raise ValueError(f"bounded_outputs needs {lo} flags, got {bounded_outputs}")
        #: the output rows of the horizon that have bounds (and a slack each)
        self.bounded_rows = np.flatnonzero(np.tile(mask, f))
        n, ns = f * m, len(self.bounded_rows)
        self.predictor, self.limits = pr, limits
        self.s_y = np.kron(np.tril(np.ones((f, f))), np.eye(lo))
        self.s_u = np.kron(np.tril(np.ones((f, f))), np.eye(m))
        self.g = self.s_y @ pr.l_u
        self._free_w = self.s_y @ pr.l_w  # the free response's past part, f*l x p(l+m)
        g_b = self.g[self.bounded_rows]
        self._g_bounded = g_b
        # where the y lower and upper bounds sit in the constraint vectors
        self._y_lo = slice(2 * n, 2 * n + ns)
        self._y_hi = slice(2 * n + ns, 2 * n + 2 * ns)
        self.q_diag = np.tile(np.asarray(q_weights, float), f)
        gq = self.g.T * self.q_diag
        #: Hessian of the increments (n x n); the slacks' block is ``slack_weight I``
        self.p = 2.0 * (gq @ self.g + np.diag(np.tile(np.asarray(r_weights, float), f)))
        self._gq2 = 2.0 * gq
        rho = np.broadcast_to(np.asarray(slack_penalty, float), (lo,))
        if np.any(rho <= 0.0) or slack_weight < 0.0:
            raise ValueError(f"slack penalty must be positive, got {slack_penalty}, and its "
                             f"quadratic weight not negative, got {slack_weight}")
        #: the penalty per slack (one per bounded output row)
        self.rho = np.tile(rho, f)[self.bounded_rows]
        self.n_inputs, self.n_slacks = n, ns
        eye_s, zero_s = np.eye(ns), np.zeros((ns, n))
        #: constraint matrix over ``(du, s)``: du box, u box, y lower, y upper, s >= 0
        self.a = np.block([
            [np.eye(n), np.zeros((n, ns))],
            [self.s_u, np.zeros((n, ns))],
            [g_b, eye_s],
            [g_b, -eye_s],
            [zero_s, eye_s],
        ])
        self.slack_tolerance = slack_tolerance
        self.solves = 0
        self.failures = 0
        self.slack_active = 0
        self.iteration_limit = 0
        #: OSQP's iterations of the last solve (its cost: each is a few small matrix
        #: products on the factorized KKT system)
        self.last_iterations = 0
        #: the output bound violation of the last plan (one per bounded output row),
        #: output units: the least slacks its increments need
        self.last_slacks = np.zeros(ns)
        # index arrays that repeat a per-step vector over the horizon (np.tile's work
        # without its call overhead), the horizon steps, the rows without bounds
        self._output_index = np.tile(np.arange(lo), f)
        self._input_index = np.tile(np.arange(m), f)
        self._steps = np.arange(1, f + 1, dtype=float)[:, None]
        self._unbounded_rows = np.setdiff1d(np.arange(f * lo), self.bounded_rows)
        # the vectors of every sample, laid out once: the slacks' penalty ends q, and
        # the constraint rows that never change are set here
        self._q = np.concatenate([np.zeros(n), self.rho])
        self._lower = np.concatenate([np.zeros(2 * n + ns), np.full(ns, -_INF), np.zeros(ns)])
        self._upper = np.concatenate([np.zeros(2 * n), np.full(ns, _INF), np.zeros(ns),
                                      np.full(ns, _INF)])
        p_full = np.zeros((n + ns, n + ns))
        p_full[:n, :n] = self.p
        p_full[n:, n:] = np.eye(ns) * slack_weight
        self._solver = osqp.OSQP()
        rows = self.a.shape[0]
        self._solver.setup(
            sp.csc_matrix(np.triu(p_full)), np.zeros(n + ns), sp.csc_matrix(self.a),
            -np.ones(rows), np.ones(rows),
            verbose=False, warm_starting=True, polishing=False,
            eps_abs=eps, eps_rel=eps, max_iter=max_iter,
            # rho adapted on a fixed count, not on measured time (OSQP's default): the
            # same QP takes the same iterations on every machine and run
            adaptive_rho_interval=25,
        )

    def qp_vectors(
        self, y_now: np.ndarray, w_p: np.ndarray, u_prev: np.ndarray, reference: np.ndarray,
        limits: MpcLimits | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``l``, ``u`` of this step over ``(du, s)`` and the free response ``F``.

        Built with index arrays and ufuncs into buffers laid out once (the slacks'
        constant rows set at construction): NumPy's Python-level helpers (``tile``,
        ``clip``, ``delete``) cost 5-15 us a call on the build machine, and this runs
        every sample inside the 1 ms tick.

        :param y_now: present outputs (l,).
        :param w_p: past increments (p*(l+m),).
        :param u_prev: inputs applied last step (m,).
        :param reference: output reference over the horizon (f*l,).
        :param limits: this step's bounds instead of the constructor's; each field per
            step (length m or l, repeated over the horizon) or, for ``y_min`` and
            ``y_max``, over the whole horizon (length f*l).
        """
        lim = limits if limits is not None else self.limits
        rows, n = self.bounded_rows, self.n_inputs
        free = y_now[self._output_index] + self._free_w @ w_p
        q = self._q
        q[:n] = self._gq2 @ (free - reference)
        du_lo, du_hi, u_lo, u_hi = self.hard_boxes(u_prev, lim)
        y_lo, y_hi = self._horizon(lim.y_min), self._horizon(lim.y_max)
        unbounded = self._unbounded_rows
        if unbounded.size and (
            (y_lo[unbounded] > -_NO_BOUND).any() or (y_hi[unbounded] < _NO_BOUND).any()
        ):
            raise ValueError("a bound on an output this MPC was built without bounds for")
        u_prev_f = u_prev[self._input_index]
        free_b = free[rows]
        lower, upper = self._lower, self._upper
        lower[:n], upper[:n] = du_lo, du_hi
        lower[n : 2 * n] = u_lo - u_prev_f
        upper[n : 2 * n] = u_hi - u_prev_f
        lower[self._y_lo] = y_lo[rows] - free_b
        upper[self._y_hi] = y_hi[rows] - free_b
        # (the constant rows: upper of the y lower bounds, lower of the y upper bounds
        # and of s >= 0, upper of s, set at construction)
        return (
            q.copy(),
            np.maximum(lower, -_INF),
            np.minimum(upper, _INF),
            free,
        )

    def hard_boxes(
        self, u_prev: np.ndarray, limits: MpcLimits
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Increment and input bounds over the horizon (f*m each), made consistent:
        the input box of step j clipped to ``u(k-1) + j [du_min, du_max]`` (what the
        increments can reach), so that ``u(k-1)`` outside its box moves back at the
        fastest allowed rate. Empty boxes (``min > max``) are refused.

        :param u_prev: inputs applied last step (m,).
        :param limits: this step's bounds.
        :raises ValueError: a bound's minimum above its maximum.
        """
        lim = limits
        if _empty_box(lim):
            raise ValueError("an input or increment bound has its minimum above its maximum")
        # a box that does not hold zero increments cannot be held over the horizon:
        # widen it to zero (OSQP would otherwise be handed an infeasible problem)
        du_min, du_max = np.minimum(lim.du_min, 0.0), np.maximum(lim.du_max, 0.0)
        steps = self._steps  # j = 1..f, one row per horizon step
        # an infinite increment bound gives an infinite reach; the caller clamps the
        # constraint vectors to OSQP's infinity
        reach_lo = u_prev + steps * du_min
        reach_hi = u_prev + steps * du_max
        # np.clip(a, lo, hi) is minimum(maximum(a, lo), hi); lo <= hi here
        u_lo = np.minimum(np.maximum(lim.u_min, reach_lo), reach_hi).ravel()
        u_hi = np.minimum(np.maximum(lim.u_max, reach_lo), reach_hi).ravel()
        index = self._input_index
        return du_min[index], du_max[index], u_lo, u_hi

    def _horizon(self, bound: np.ndarray) -> np.ndarray:
        b = np.asarray(bound, float)
        return b if b.size == self._output_index.size else b[self._output_index]

    def solve(
        self, y_now: np.ndarray, w_p: np.ndarray, u_prev: np.ndarray, reference: np.ndarray,
        limits: MpcLimits | None = None,
    ) -> np.ndarray | None:
        """Future increments (f*m,) of the one soft QP of this sample, or ``None``
        (counted in ``failures``) if OSQP gave no finite iterate or an input or
        increment box is empty (its minimum above its maximum).

        The first increment is clipped into the hard boxes (of step 1); at the
        iteration budget the iterate is used as it is (counted in
        ``iteration_limit``), never solved again.

        :param y_now: present outputs (l,).
        :param w_p: past increments.
        :param u_prev: inputs applied last step.
        :param reference: output reference over the horizon (f*l,).
        :param limits: this step's bounds (see :meth:`qp_vectors`).
        """
        lim = limits if limits is not None else self.limits
        if _empty_box(lim):
            # no input can meet an empty box: the caller's fallback, counted (raising
            # here would stop the TCU's tick)
            self.solves += 1
            self.failures += 1
            return None
        q, lower, upper, _ = self.qp_vectors(y_now, w_p, u_prev, reference, lim)
        self._solver.update(q=q, l=lower, u=upper)
        result = self._solver.solve(raise_error=False)  # statuses are counted, not raised
        self.solves += 1
        self.last_iterations = int(result.info.iter)
        status = result.info.status_val
        x = np.asarray(result.x, float) if result.x is not None else np.array([])
        usable = status in _SOLVED or status == _MAX_ITER_REACHED
        if not usable or x.size != self.n_inputs + self.n_slacks or not np.all(np.isfinite(x)):
            # the soft QP is feasible and bounded for every right-hand side: an
            # infeasibility or unboundedness verdict is numerical trouble, not an answer
            self.failures += 1
            return None
        if status == _MAX_ITER_REACHED:  # the iterate at the budget, never a second solve
            self.iteration_limit += 1
        du = x[: self.n_inputs].copy()
        # the plan's own violation of the output bounds: the slacks it needs (an
        # iterate stopped at the budget may carry larger slacks than its du needs)
        y_plan = self._g_bounded @ du
        self.last_slacks = np.maximum(0.0, np.maximum(lower[self._y_lo] - y_plan,
                                                      y_plan - upper[self._y_hi]))
        if np.count_nonzero(self.last_slacks > self.slack_tolerance):
            self.slack_active += 1
        m = self.predictor.inputs
        # step 1 of the hard boxes: the increment box and the input box, in increments
        lo = np.maximum(lower[:m], lower[self.n_inputs : self.n_inputs + m])
        hi = np.minimum(upper[:m], upper[self.n_inputs : self.n_inputs + m])
        du[:m] = np.minimum(np.maximum(du[:m], lo), hi)  # np.clip, without its overhead
        return du
