"""The LQR terminal cost ``P`` of eq. 13: the discrete algebraic Riccati equation."""

from __future__ import annotations

import numpy as np

from marl_highway.config import CostWeights


def solve_dare(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, tol: float = 1e-12
) -> np.ndarray:
    """The minimal positive semidefinite solution of the discrete algebraic Riccati equation

    ``P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA``, by value iteration from ``P = Q``. Works where
    unpenalised, uncontrollable integrator modes (the truck's ``p_x``) make the classical
    stabilising solution undefined.
    """
    p = q.copy()
    for _ in range(100000):
        gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        nxt = q + a.T @ p @ (a - b @ gain)
        nxt = 0.5 * (nxt + nxt.T)
        if np.max(np.abs(nxt - p)) <= tol * max(1.0, np.max(np.abs(nxt))):
            return nxt
        p = nxt
    raise RuntimeError("the Riccati iteration did not converge")


def riccati_residual(p: np.ndarray, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray):
    """Max-abs residual of the DARE for ``P``."""
    gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return float(np.max(np.abs(q + a.T @ p @ a - a.T @ p @ b @ gain - p)))


def terminal_weights(cost: CostWeights) -> tuple[np.ndarray, np.ndarray]:
    """``Q (5, 5)`` and ``R (2, 2)`` (input order ``[delta, a]``) of eq. 13."""
    q = np.diag([0.0, cost.lateral, cost.speed, cost.heading, cost.heading])
    r = np.diag([cost.steer, cost.accel])
    return q, r
