"""The truck's stage cost (paper eq. 13), shared by the reward, the metrics and the MPC.

Only arithmetic is used, so the same function evaluates numpy arrays and CasADi symbols.
"""

from __future__ import annotations

from typing import Any

from marl_highway.config import CostWeights


def stage_cost(
    p_y: Any,
    v_x: Any,
    theta_1: Any,
    theta_2: Any,
    delta: Any,
    accel: Any,
    previous_delta: Any,
    previous_accel: Any,
    lateral_reference: Any,
    speed_reference: Any,
    weights: CostWeights,
) -> Any:
    """``||x - x_r||_Q^2 + ||u||_R^2 + ||u - u_prev||_{R_d}^2`` for one step.

    With ``Q = diag(0, q_y, q_v, q_theta, q_theta)``, ``R = diag(q_a, q_delta)`` and
    ``R_d = diag(q_da, q_ddelta)``; ``x_r = [0, lateral_reference, speed_reference, 0, 0]``
    and ``u_r = 0``. Positions in m, speeds in m/s, steering in rad, accelerations in m/s^2.
    """
    lateral_error = p_y - lateral_reference
    speed_error = v_x - speed_reference
    delta_change = delta - previous_delta
    accel_change = accel - previous_accel
    return (
        weights.lateral * lateral_error * lateral_error
        + weights.speed * speed_error * speed_error
        + weights.heading * (theta_1 * theta_1 + theta_2 * theta_2)
        + weights.accel * accel * accel
        + weights.steer * delta * delta
        + weights.accel_rate * accel_change * accel_change
        + weights.steer_rate * delta_change * delta_change
    )
