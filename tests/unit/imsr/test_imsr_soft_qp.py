"""The torque MPC's one always-feasible QP (tcu.imsr.mpc): soft output bounds with an
exact L1 penalty, hard input boxes made consistent, the iteration budget's iterate.

The reference is an independent dense solve: the problem is built here from the
predictor's matrices by its definition (eq. 14-16, not from the MPC's own QP data) and
solved by Clarabel (an interior-point method, to 1e-10; OSQP is ADMM) on seeded random
instances; a hard problem's infeasibility is decided by an LP (scipy's HiGHS), its
Lagrange multipliers are Clarabel's duals. scipy's SLSQP was tried first: it stopped
short of the optimum ("positive directional derivative") on half the instances.
"""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr.spc import SubspacePredictor, identify

P_, F_, M_, L_ = 4, 6, 3, 2  # past, future horizon, inputs, outputs
N_ = F_ * M_


def _predictor(seed: int) -> SubspacePredictor:
    """Identified from a stable 3-input, 2-output, 4-state system with output noise."""
    rng = np.random.default_rng(seed)
    a = np.diag([0.95, 0.8, 0.6, 0.3])
    b, c = rng.normal(size=(4, 3)) * 0.3, rng.normal(size=(2, 4))
    u = np.repeat(rng.choice([-1.0, 1.0], size=(400, 3)), 5, axis=0)
    x, y = np.zeros(4), np.zeros((len(u), 2))
    for k in range(len(u)):
        y[k] = c @ x + rng.normal(scale=0.01, size=2)
        x = a @ x + b @ u[k]
    return identify(u, y, past=P_, future=F_)


class Instance:
    """One QP instance and its dense definition (eq. 14-16, written out here)."""

    def __init__(self, seed: int, infeasible: bool, rho: float = 50.0, w: float = 0.0) -> None:
        rng = np.random.default_rng(1000 + seed)
        self.pred = _predictor(seed)
        self.q_w, self.r_w, self.rho, self.w = np.array([1.0, 0.5]), np.full(3, 0.05), rho, w
        self.y_now = rng.uniform(-0.5, 0.5, size=2)
        self.w_p = rng.normal(scale=0.05, size=P_ * (L_ + M_))
        self.u_prev = rng.uniform(-0.5, 0.5, size=3)
        # output 2's reference 1..2 away from zero, its band around zero: the band binds
        far = rng.uniform(1.0, 2.0) * rng.choice([-1.0, 1.0])
        self.reference = np.tile([rng.uniform(-2.0, 2.0), far], F_)
        self.du_max = np.full(3, 0.05 if infeasible else 0.3)
        centre = rng.uniform(-0.2, 0.2)
        # infeasible: a narrow band far from where small increments can take output 2
        band = (centre + 4.0, 0.05) if infeasible else (centre, 0.4)
        self.limits = MpcLimits(
            u_min=np.full(3, -1.0), u_max=np.full(3, 1.0), du_min=-self.du_max,
            du_max=self.du_max, y_min=np.array([-np.inf, band[0] - band[1]]),
            y_max=np.array([np.inf, band[0] + band[1]]),
        )
        lower_tri = np.tril(np.ones((F_, F_)))
        s_y, s_u = np.kron(lower_tri, np.eye(L_)), np.kron(lower_tri, np.eye(M_))
        self.g = s_y @ self.pred.l_u
        self.free = np.tile(self.y_now, F_) + s_y @ self.pred.l_w @ self.w_p
        qd = np.tile(self.q_w, F_)
        self.hess = 2.0 * (self.g.T @ np.diag(qd) @ self.g + np.diag(np.tile(self.r_w, F_)))
        self.lin = 2.0 * self.g.T @ (qd * (self.free - self.reference))
        self.s_u = s_u
        self.rows = np.arange(1, F_ * L_, 2)  # output 2's rows: the bounded ones
        self.y_lo = np.tile(self.limits.y_min, F_)[self.rows] - self.free[self.rows]
        self.y_hi = np.tile(self.limits.y_max, F_)[self.rows] - self.free[self.rows]

    def mpc(self, **kw: object) -> DataDrivenMpc:
        settings: dict[str, object] = {"eps": 1e-8, "max_iter": 200_000,
                                       "slack_weight": self.w, **kw}
        return DataDrivenMpc(self.pred, self.q_w, self.r_w, self.limits,
                             slack_penalty=settings.pop("rho", self.rho),  # type: ignore[arg-type]
                             **settings)  # type: ignore[arg-type]

    def solve(self, mpc: DataDrivenMpc) -> np.ndarray | None:
        return mpc.solve(self.y_now, self.w_p, self.u_prev, self.reference)

    def u_rows(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.tile(self.limits.u_min - self.u_prev, F_),
                np.tile(self.limits.u_max - self.u_prev, F_))

    def violation(self, du: np.ndarray) -> np.ndarray:
        gy = self.g[self.rows] @ du
        return np.maximum(0.0, np.maximum(self.y_lo - gy, gy - self.y_hi))

    def soft_cost(self, du: np.ndarray, rho: float | None = None) -> float:
        """The soft problem's cost with the least slacks for ``du`` (the penalty of the
        violation: ``rho |v|_1 + w/2 |v|^2``)."""
        r = self.rho if rho is None else rho
        v = self.violation(du)
        return float(0.5 * du @ self.hess @ du + self.lin @ du + r * v.sum()
                     + 0.5 * self.w * v @ v)

    def dense_soft(self, rho: float | None = None) -> np.ndarray:
        """Clarabel on the soft problem in ``(du, s)``."""
        r = self.rho if rho is None else rho
        ns = len(self.rows)
        h = np.zeros((N_ + ns, N_ + ns))
        h[:N_, :N_] = self.hess
        h[N_:, N_:] = self.w * np.eye(ns)
        u_lo, u_hi = self.u_rows()
        gb, eye, zero = self.g[self.rows], np.eye(ns), np.zeros((N_, ns))
        i_n = np.eye(N_)
        a = np.vstack([  # a z <= b
            np.hstack([i_n, zero]), np.hstack([-i_n, zero]),
            np.hstack([self.s_u, zero]), np.hstack([-self.s_u, zero]),
            np.hstack([-gb, -eye]), np.hstack([gb, -eye]), np.hstack([zero.T, -eye]),
        ])
        b = np.concatenate([np.tile(self.du_max, F_), np.tile(self.du_max, F_), u_hi, -u_lo,
                            -self.y_lo, self.y_hi, np.zeros(ns)])
        x, _ = _clarabel(h, np.concatenate([self.lin, np.full(ns, r)]), a, b)
        return x[:N_]

    def hard_a(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All hard constraints as ``lo <= A du <= hi``."""
        u_lo, u_hi = self.u_rows()
        a = np.vstack([np.eye(N_), self.s_u, self.g[self.rows]])
        lo = np.concatenate([np.tile(-self.du_max, F_), u_lo, self.y_lo])
        hi = np.concatenate([np.tile(self.du_max, F_), u_hi, self.y_hi])
        return a, lo, hi

    def hard_feasible(self) -> bool:
        """An LP (HiGHS) on the hard constraints: is there any feasible ``du``?"""
        a, lo, hi = self.hard_a()
        res = linprog(np.zeros(N_), A_ub=np.vstack([a, -a]), b_ub=np.concatenate([hi, -lo]),
                      bounds=[(None, None)] * N_, method="highs")
        assert res.status in (0, 2), res.message  # 0 optimal, 2 infeasible
        return bool(res.status == 0)

    def dense_hard(self) -> tuple[np.ndarray, float]:
        """Clarabel on the hard problem, and the largest Lagrange multiplier of an
        output row (its duals)."""
        a, lo, hi = self.hard_a()
        x, z = _clarabel(self.hess, self.lin, np.vstack([a, -a]), np.concatenate([hi, -lo]))
        rows = len(a)
        lam = z[:rows] + z[rows:]  # upper and lower side of each row (one is zero)
        return x, float(np.max(lam[2 * N_ :], initial=0.0))


def _clarabel(h: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """``min 1/2 x' h x + c' x  s.t.  a x <= b`` by Clarabel (an interior-point method,
    independent of OSQP's ADMM), to its tight tolerances; the solution and the duals."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(h)), c, sp.csc_matrix(a), b,
                                    [clarabel.NonnegativeConeT(len(b))], settings)
    sol = solver.solve()
    assert str(sol.status) == "Solved", sol.status
    return np.asarray(sol.x), np.asarray(sol.z)


@pytest.mark.parametrize("w", [0.0, 20.0], ids=["L1", "L1+L2"])
@pytest.mark.parametrize("infeasible", [False, True], ids=["feasible", "hard-infeasible"])
@pytest.mark.parametrize("seed", range(6))
def test_soft_qp_equals_an_independent_dense_solve(seed: int, infeasible: bool, w: float) -> None:
    inst = Instance(seed, infeasible, w=w)
    assert inst.hard_feasible() is not infeasible  # the instance is what it says
    mpc = inst.mpc(bounded_outputs=(False, True))
    du = inst.solve(mpc)
    assert du is not None and mpc.failures == 0 and mpc.iteration_limit == 0
    dense = inst.dense_soft()
    # same optimum (the L1 form: the least slacks for each du) and the same decision;
    # strictly convex in du, so the decision is unique
    assert inst.soft_cost(du) == pytest.approx(inst.soft_cost(dense), rel=1e-5, abs=1e-7)
    np.testing.assert_allclose(du, dense, atol=1e-4)  # agreed to 5e-6 when written
    # the hard input boxes hold; the output bounds are left only when they must be
    u_lo, u_hi = inst.u_rows()
    assert np.all(np.abs(du) <= np.tile(inst.du_max, F_) + 1e-6)
    assert np.all(inst.s_u @ du >= u_lo - 1e-6) and np.all(inst.s_u @ du <= u_hi + 1e-6)
    assert (mpc.slack_active == 1) is infeasible
    if infeasible:  # the slacks are the violation of the returned plan
        np.testing.assert_allclose(mpc.last_slacks, inst.violation(du), atol=1e-5)


@pytest.mark.parametrize("w", [0.0, 20.0], ids=["L1", "L1+L2"])
@pytest.mark.parametrize("seed", range(6))
def test_exact_penalty_gives_the_hard_solution_when_it_exists(seed: int, w: float) -> None:
    inst = Instance(seed, infeasible=False, w=w)
    hard, lam_max = inst.dense_hard()
    # rho above the hard optimum's largest output multiplier: the hard answer, s = 0
    mpc = inst.mpc(rho=max(2.0 * lam_max, 1.0))
    du = inst.solve(mpc)
    assert du is not None and mpc.slack_active == 0
    np.testing.assert_allclose(du, hard, atol=1e-4)
    assert float(np.max(mpc.last_slacks, initial=0.0)) < 1e-6
    if lam_max > 1e-3:
        # and the threshold is real: below the multiplier the penalty is not exact, the
        # soft optimum leaves the band and costs less than the hard one
        low = inst.mpc(rho=0.5 * lam_max)
        du_low = inst.solve(low)
        assert du_low is not None and low.slack_active == 1
        assert inst.soft_cost(du_low, 0.5 * lam_max) < inst.soft_cost(hard, 0.5 * lam_max) - 1e-6


def test_some_instances_have_binding_output_bounds() -> None:
    """The exactness test is not vacuous: the band binds in some feasible instances."""
    assert sum(Instance(s, infeasible=False).dense_hard()[1] > 1e-3 for s in range(6)) >= 2


@pytest.mark.parametrize("seed", range(4))
def test_iteration_budget_returns_the_iterate_inside_the_hard_boxes(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    inst = Instance(seed, infeasible=seed % 2 == 1)
    mpc = inst.mpc(eps=1e-9, max_iter=3)  # stops at the budget, far from converged
    calls = []
    solve = mpc._solver.solve
    monkeypatch.setattr(mpc._solver, "solve", lambda **k: calls.append(1) or solve(**k))
    du = inst.solve(mpc)
    assert du is not None and len(calls) == 1  # one solve, no second
    assert mpc.iteration_limit == 1 and mpc.failures == 0 and mpc.last_iterations == 3
    first = inst.u_prev + du[:M_]
    assert np.all(np.abs(du[:M_]) <= inst.du_max)
    assert np.all(first >= inst.limits.u_min) and np.all(first <= inst.limits.u_max)


def test_input_outside_its_box_moves_back_at_the_fastest_rate() -> None:
    """A limit that moved (u(k-1) outside [u_min, u_max]) leaves the QP feasible: the
    input returns at the increment limit, not an infeasible QP."""
    inst = Instance(0, infeasible=False)
    inst.u_prev = np.array([5.0, -5.0, 0.0])  # 4 units above / below the box, 0.3 a step
    mpc = inst.mpc()
    du = inst.solve(mpc)
    assert du is not None and mpc.failures == 0 and mpc.iteration_limit == 0
    np.testing.assert_allclose(du[:2], [-0.3, 0.3], atol=1e-6)
    # consistent boxes: each step's input box is what the increments can reach
    _, _, u_lo, u_hi = mpc.hard_boxes(inst.u_prev, inst.limits)
    steps = np.arange(1, F_ + 1)
    np.testing.assert_allclose(u_hi.reshape(F_, M_)[:, 0], 5.0 - 0.3 * steps)
    np.testing.assert_allclose(u_lo.reshape(F_, M_)[:, 1], -5.0 + 0.3 * steps)
    assert np.all(u_lo <= u_hi)


def test_refuses_bounds_it_cannot_hold() -> None:
    inst = Instance(0, infeasible=False)
    mpc = inst.mpc(bounded_outputs=(False, True))
    slip_bound = MpcLimits(inst.limits.u_min, inst.limits.u_max, inst.limits.du_min,
                           inst.limits.du_max, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="without bounds"):
        mpc.solve(inst.y_now, inst.w_p, inst.u_prev, inst.reference, slip_bound)
    empty = MpcLimits(np.full(3, 1.0), np.full(3, -1.0), inst.limits.du_min,
                      inst.limits.du_max, inst.limits.y_min, inst.limits.y_max)
    with pytest.raises(ValueError, match="minimum above its maximum"):
        mpc.hard_boxes(inst.u_prev, empty)
    # in the loop an empty box is the caller's fallback, counted, not an exception
    assert mpc.solve(inst.y_now, inst.w_p, inst.u_prev, inst.reference, empty) is None
    assert mpc.failures == 1 and mpc.solves == 1
    with pytest.raises(ValueError, match="positive"):
        inst.mpc(rho=0.0)
