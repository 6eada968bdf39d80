"""Where a lane change can end: the speed at which the truck is alongside a gap of the target
lane by the time a lane change could end, the speed reference of ``lc`` / ``rc``.

The horizon (6 s) is shorter than a lane change at 1 degree of steering (about 8 s), so a
plan that drops back or pulls ahead to a gap never sees, within its horizon, the lateral
progress it buys, and the LQR terminal cost values every terminal state as if the lane were
free. The speed reference tells the horizon's end where the gap is: among constant speeds
``v`` from ``(1 - gap_slowdown) v_ref`` to ``v_ref + speed_margin`` (steps of
``gap_speed_step``), each reached from the current speed at ``gap_ramp_accel``, those that
put the truck's joint outside the window of every predicted target-lane vehicle at the
look-ahead time ``T = max(N dt, lane_change_time)`` are clear (the windows are the
lane-change constraints' ``[x_i - a1, x_i + a2]``, see ``policies.mpc``; beyond the horizon
each vehicle drives on at its predicted speed at stage ``N``); the reference is the clear
speed nearest ``v_ref`` (the faster on a tie), or ``v_ref`` when none is clear or ``v_ref``
itself is. Since the windows move with the
prediction, a prediction that has a car making room along the plan keeps the reference at
``v_ref``, and one that has it staying alongside asks the truck to drop back or pull ahead.
"""

from __future__ import annotations

import numpy as np

from policies.mpc.config import LaneProblem, Maneuver
from policies.prediction import Prediction


def distance_at_speed(
    speed: float, targets: np.ndarray, accel: float, duration: float
) -> np.ndarray:
    """m travelled in ``duration`` s from ``speed`` m/s towards each of ``targets (C,)`` m/s,
    changing speed at ``accel`` m/s^2 until it is reached, then holding it."""
    change = targets - speed
    ramp = np.minimum(np.abs(change) / accel, duration)
    reached = speed + np.sign(change) * accel * ramp
    return 0.5 * (speed + reached) * ramp + reached * (duration - ramp)


def lane_change_time(problem: LaneProblem) -> float:
    """s a lane change of one lane width takes at the steering limit: the S-curve of the
    largest curvature ``tan(delta_max) / l_1`` whose lateral offset is the lane width
    (``W = kappa L^2 / 4`` over a length ``L``), at the reference speed."""
    truck, road = problem.truck, problem.road
    curvature = np.tan(truck.max_steer) / truck.l1
    length = 2.0 * np.sqrt(road.lane_width / curvature)
    return float(length / truck.reference_speed)


def target_lane_windows(
    problem: LaneProblem, x0: np.ndarray, lane: int, prediction: Prediction, lookahead: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` ``(W,)`` in m: the windows of the joint's ``p_x`` at ``lookahead`` s
    that overlap a predicted target-lane vehicle (with the lane-change constraints' margins);
    past the horizon a vehicle drives on at its speed of the last stage."""
    cfg, road, truck = problem.config, problem.road, problem.truck
    target = lane + problem.maneuver.lane_offset
    start = prediction.states[0]
    in_target = prediction.valid[0] & prediction.valid[-1]
    in_target &= road.lane_of(start[:, 1]) == target
    in_target &= np.abs(start[:, 0] - x0[0]) <= cfg.consider_range
    beyond = max(lookahead - prediction.horizon * problem.dt, 0.0)
    last = prediction.states[-1, in_target]
    end = last[:, 0] + beyond * last[:, 2] * np.cos(last[:, 3])
    front_margin = cfg.distance_margin + cfg.time_headway * max(float(x0[2]), 0.0)
    low = end - (truck.l1 + prediction.rear_length[in_target] + front_margin)
    high = end + (truck.l2 + prediction.front_length[in_target] + cfg.rear_margin)
    return low, high


def gap_speed_reference(
    problem: LaneProblem,
    x0: np.ndarray,
    lane: int,
    prediction: Prediction,
    speed_reference: float,
) -> float:
    """The speed reference in m/s of a lane change (module docstring); ``speed_reference``
    itself for ``nc``, without the setting, or when the prediction is shorter than the
    horizon."""
    cfg = problem.config
    if (
        problem.maneuver is Maneuver.KEEP
        or not cfg.gap_speed_reference
        or prediction.horizon < cfg.horizon
    ):
        return speed_reference
    duration = max(cfg.horizon * problem.dt, lane_change_time(problem))
    low, high = target_lane_windows(problem, x0, lane, prediction, duration)
    if low.size == 0:
        return speed_reference
    slowest = (1.0 - cfg.gap_slowdown) * speed_reference
    fastest = speed_reference + cfg.speed_margin
    below = np.arange(speed_reference, slowest - 1e-9, -cfg.gap_speed_step)
    above = np.arange(speed_reference, fastest + 1e-9, cfg.gap_speed_step)[1:]
    candidates = np.concatenate([below, above])
    end = x0[0] + distance_at_speed(float(x0[2]), candidates, cfg.gap_ramp_accel, duration)
    blocked = ((end[:, None] > low[None, :]) & (end[:, None] < high[None, :])).any(axis=1)
    if not blocked[0] or blocked.all():
        return speed_reference
    offsets = np.abs(candidates - speed_reference)
    # nearest clear speed; on a tie the faster one (lexsort: last key first)
    order = np.lexsort((-candidates, offsets))
    return float(candidates[order[~blocked[order]][0]])
