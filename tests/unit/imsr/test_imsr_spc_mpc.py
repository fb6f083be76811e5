"""Subspace predictor (eq. A4-A7); the MPC's QP (eq. 14-16) is tested in
test_imsr_soft_qp.py."""

from __future__ import annotations

import numpy as np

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
