"""Subspace predictor (eq. A4-A7) and the MPC's QP (eq. 14-16)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import LinearConstraint, minimize

from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr.spc import fit_percent, identify, past_vector


def _system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A stable 3-input, 2-output, 4-state discrete system with output noise."""
    rng = np.random.default_rng(seed)
    a = np.diag([0.95, 0.8, 0.6, 0.3])
    b = rng.normal(size=(4, 3)) * 0.3
    c = rng.normal(size=(2, 4))
    u = np.repeat(rng.choice([-1.0, 1.0], size=(n // 5, 3)), 5, axis=0)  # PRBS, 5-hold
    x = np.zeros(4)
    y = np.zeros((len(u), 2))
    for k in range(len(u)):
        y[k] = c @ x + rng.normal(scale=0.01, size=2)
        x = a @ x + b @ u[k]
    return u, y


def test_predictor_reproduces_held_out_data() -> None:
    u, y = _system(4000, 0)
    pred = identify(u[:3000], y[:3000], past=8, future=10)
    du, dy = np.diff(u[3000:], axis=0), np.diff(y[3000:], axis=0)
    measured, predicted = [], []
    for k in range(8, len(du) - 10, 10):
        dyf = pred.predict(past_vector(dy, du, k, 8), du[k : k + 10].ravel()).reshape(10, 2)
        # np.diff: dy[k] = y(k+1) - y(k), so the present output of W_p(k) is y(k+1)
        y_now = y[3000 + k + 1]
        measured.append(y[3000 + k + 2 : 3000 + k + 12])
        predicted.append(y_now + np.cumsum(dyf, axis=0))
    fit = fit_percent(np.vstack(measured), np.vstack(predicted))
    print(f"held-out 10-step fit {fit}")
    assert np.all(fit > 90.0), fit
    # causal: no future input acts on an earlier output
    assert np.allclose(pred.l_u[:2, 3:], 0.0)


def _mpc(seed: int) -> tuple[DataDrivenMpc, tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    u, y = _system(2000, seed)
    pred = identify(u, y, past=4, future=6)
    limits = MpcLimits(
        u_min=np.full(3, -1.0), u_max=np.full(3, 1.0), du_min=np.full(3, -0.3),
        du_max=np.full(3, 0.3), y_min=np.array([-np.inf, -0.8]),
        y_max=np.array([np.inf, 0.8]),
    )
    mpc = DataDrivenMpc(pred, np.array([1.0, 0.1]), np.full(3, 0.05), limits)
    w_p = rng.normal(scale=0.05, size=4 * 5)
    u_prev = rng.uniform(-0.5, 0.5, size=3)
    y_now = np.array([rng.uniform(-0.5, 0.5), 0.0])
    reference = np.tile([rng.uniform(-2.0, 2.0), 0.0], 6)
    return mpc, (y_now, w_p, u_prev, reference)


@pytest.mark.parametrize("seed", range(5))
def test_qp_solution_equals_a_dense_solve_and_respects_the_constraints(seed: int) -> None:
    mpc, args = _mpc(seed)
    du = mpc.solve(*args)
    assert du is not None
    q, lower, upper, _ = mpc.qp_vectors(*args)
    finite_l, finite_u = np.maximum(lower, -1e9), np.minimum(upper, 1e9)
    dense = minimize(  # SLSQP: an independent dense active-set solve
        lambda x: 0.5 * x @ mpc.p @ x + q @ x, np.zeros(len(q)), jac=lambda x: mpc.p @ x + q,
        constraints=[LinearConstraint(mpc.a, finite_l, finite_u)], method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )
    cost = 0.5 * du @ mpc.p @ du + q @ du
    assert cost == pytest.approx(dense.fun, rel=1e-4, abs=1e-6)
    np.testing.assert_allclose(du, dense.x, atol=2e-3)
    ax = mpc.a @ du
    assert np.all(ax >= lower - 1e-5) and np.all(ax <= upper + 1e-5)


def test_unsolvable_qp_is_counted() -> None:
    mpc, (y_now, w_p, _, reference) = _mpc(0)
    out = mpc.solve(y_now, w_p, np.full(3, 5.0), reference)  # u(k-1) far outside the box
    assert out is None and mpc.failures == 1
