"""A scripted truck that proves a scenario feasible: it leans at the deepest lean the
lane-change constraints allow beside a car, holds a constant speed offset, and merges once a
large enough gap of the exit-side lane is alongside.

It is no planner: it knows the margins the MPC uses and nothing of the cars' drivers; a
scenario that none of a few such trucks solves is one the planner could not be blamed for
(``coupling.experiment.feasibility``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.drivers import DriverParams
from marl_highway.world import OBS
from policies.idm import idm_acceleration
from policies.mpc.config import MPCConfig

ORACLE_SPEED_OFFSETS = (0.0, -1.0, 1.0, -2.0)
"""m/s relative to the reference speed, in the order the strategies are tried."""

FOLLOWING = DriverParams(1e3, 1.0, 2.0, 2.0, 3.0, 0.0)
"""The oracle's car following: IDM's interaction term only (a desired speed out of reach;
the speed offset is tracked on its own), 1 s headway, 2 m jam distance."""


@dataclass(frozen=True)
class GapOracle:
    """The scripted truck at ``speed_offset`` m/s from the reference speed (module docstring).

    Lateral: the joint is steered to a set-point with a critically damped second-order law at
    ``lateral_frequency`` rad/s, within the steering limit; the set-point is the lean (the
    target lane's centre plus a car's half width, the MPC's ``lateral_margin`` and the span
    ``d_w``) until every target-lane vehicle is outside the lane-change window of the joint
    (``[x_i - a1, x_i + a2]``, the MPC's margins), then the target lane's centre. Longitudinal:
    the offset speed, reached at ``speed_gain`` 1/s, but never faster than IDM behind the
    leader of its lane (and, while merging, of the target lane).
    """

    env: EnvConfig
    speed_offset: float = 0.0
    mpc: MPCConfig = field(default_factory=MPCConfig)
    lateral_frequency: float = 0.6
    speed_gain: float = 1.0
    car_half_width: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "car_half_width", 0.5 * self.env.car.width)

    def reset(self, seed: int | None = None) -> None:
        """Stateless: the merge decision is remade every step from the observation."""

    def act(self, observation: np.ndarray) -> np.ndarray:
        """``[delta, a]`` for the truck's observation ``(K + 1, F)``."""
        rows = np.asarray(observation, dtype=np.float64)
        own, others = rows[0], rows[1:][rows[1:, OBS["present"]] > 0.5]
        road, truck, cfg = self.env.road, self.env.truck, self.mpc
        x, y, v, heading = (own[OBS[n]] for n in ("p_x", "p_y", "v_x", "theta_1"))
        lane = int(road.lane_of(y))
        lanes = road.lane_of(others[:, OBS["p_y"]])
        towards = road.towards_goal(lane)
        target = lane + towards
        in_target = others[lanes == target]
        set_point = road.lane_centre(target)
        merging = towards != 0 and self.gap_alongside(x, v, in_target)
        if towards != 0 and not merging:  # lean: beside the target lane's cars, not in it
            span = 0.5 * truck.width + cfg.span_margin
            set_point -= towards * (self.car_half_width + cfg.lateral_margin + span)
        omega = self.lateral_frequency
        speed = max(v, 1.0)
        steer = truck.l1 * (omega**2 * (set_point - y) - 2.0 * omega * speed * heading) / speed**2
        steer = float(np.clip(steer, -truck.max_steer, truck.max_steer))
        accel = self.speed_gain * (truck.reference_speed + self.speed_offset - v)
        for leader_lane in {lane, target} if merging else {lane}:
            accel = min(accel, self.follow(x, v, others[lanes == leader_lane]))
        return np.array([steer, float(np.clip(accel, -truck.max_accel, truck.max_accel))])

    def merging_allowed(self, observation: np.ndarray) -> bool:
        """Whether a gap of the next lane towards the goal is alongside the truck of
        ``observation``."""
        rows = np.asarray(observation, dtype=np.float64)
        own, others = rows[0], rows[1:][rows[1:, OBS["present"]] > 0.5]
        road = self.env.road
        lane = int(road.lane_of(own[OBS["p_y"]]))
        if lane == road.goal_lane:
            return True
        target = lane + road.towards_goal(lane)
        in_target = others[road.lane_of(others[:, OBS["p_y"]]) == target]
        return self.gap_alongside(own[OBS["p_x"]], own[OBS["v_x"]], in_target)

    def gap_alongside(self, x: float, v: float, cars: np.ndarray) -> bool:
        """Whether the joint is outside every window of the vehicles ``cars (C, F)``."""
        cfg, truck = self.mpc, self.env.truck
        front = cfg.distance_margin + cfg.time_headway * max(v, 0.0)
        low = cars[:, OBS["p_x"]] - (truck.l1 + cars[:, OBS["rear_length"]] + front)
        high = cars[:, OBS["p_x"]] + (truck.l2 + cars[:, OBS["front_length"]] + cfg.rear_margin)
        return bool(np.all((x <= low) | (x >= high)))

    def follow(self, x: float, v: float, cars: np.ndarray) -> float:
        """IDM acceleration behind the nearest of ``cars (C, F)`` ahead of the tractor."""
        truck = self.env.truck
        rear = cars[:, OBS["p_x"]] - cars[:, OBS["rear_length"]]
        ahead = rear > x
        if not ahead.any():
            return np.inf
        leader = np.argmin(np.where(ahead, rear, np.inf))
        driver = FOLLOWING.as_array()[None]
        return float(
            idm_acceleration(
                np.array([v]),
                np.array([max(rear[leader] - (x + truck.l1), 0.1)]),
                np.array([cars[leader, OBS["v_x"]]]),
                np.array([True]),
                driver,
            )[0]
        )
