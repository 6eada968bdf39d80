"""The road and the vehicles on it: their frozen, validated configuration (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from marl_highway.validation import (
    check_integer,
    check_numbers,
    require,
)

KMH = 1.0 / 3.6
"""One kilometre per hour in metres per second."""


@dataclass(frozen=True)
class RoadConfig:
    """A straight highway.

    Lanes are numbered from the right: lane 0 is the rightmost, ``y`` grows to the left and
    lane ``k`` spans ``[k * lane_width, (k + 1) * lane_width]`` with its centre at
    ``(k + 0.5) * lane_width``. The truck's task is to reach ``goal_lane`` before its front
    passes ``exit_position``: the exit lane 0 before the exit (the paper's task), or the
    main lane 1 before the end of an acceleration lane 0 (an on-ramp).
    """

    num_lanes: int = 3
    """Number of lanes, 2 to 6."""
    lane_width: float = 3.75
    """Lane width in m."""
    exit_position: float = 250.0
    """Longitudinal position in m (the truck starts at x = 0) by which the truck must be in
    ``goal_lane``: the exit, or the end of the acceleration lane."""
    goal_lane: int = 0
    """The lane the truck must reach: 0 (the exit lane, on the right), or above it (from an
    acceleration lane 0 that ends at ``exit_position``, the main lane 1)."""

    def __post_init__(self) -> None:
        check_integer("RoadConfig", "num_lanes", self.num_lanes, 2, 6)
        check_numbers(self, ("lane_width", "exit_position"))
        check_integer("RoadConfig", "goal_lane", self.goal_lane, 0, self.num_lanes - 1)

    @property
    def goal_centre(self) -> float:
        """Lateral position in m of the goal lane's centre."""
        return self.lane_centre(self.goal_lane)

    def towards_goal(self, lane: int) -> int:
        """+1 when the goal lane is left of ``lane``, -1 when right of it, 0 in it."""
        return int(np.sign(self.goal_lane - lane))

    @property
    def width(self) -> float:
        """Total width of the carriageway in m."""
        return self.num_lanes * self.lane_width

    def lane_centre(self, lane: int) -> float:
        """Lateral position in m of the centre of ``lane``."""
        return (lane + 0.5) * self.lane_width

    def lane_of(self, p_y: np.ndarray | float) -> np.ndarray:
        """Lane index (int64, same shape as ``p_y``) containing each lateral position ``p_y``
        in m, clipped to ``0 .. num_lanes - 1``."""
        lane = np.floor(np.asarray(p_y, dtype=np.float64) / self.lane_width)
        return np.clip(lane, 0, self.num_lanes - 1).astype(np.int64)


@dataclass(frozen=True)
class TruckConfig:
    """Geometry and limits of the tractor-trailer (paper eq. 3).

    The state is taken at the tractor-trailer joint. The tractor occupies ``tractor_length``
    ahead of the joint along ``theta_1`` and the trailer ``length - tractor_length`` behind it
    along ``theta_2``; these are also the wheelbases ``l_1`` and ``l_2`` of the kinematic model.
    """

    length: float = 16.15
    """Overall length in m."""
    width: float = 2.54
    """Width in m."""
    tractor_length: float | None = None
    """``l_1`` in m; ``None`` means ``length / 3``."""
    max_steer: float = math.pi / 180.0
    """Steering limit in rad (symmetric; 1 degree, the predecessor simulator's)."""
    max_accel: float = 4.0
    """Acceleration limit in m/s^2 (symmetric, paper Sec. VI-B)."""
    reference_speed: float = 30.0 * KMH
    """``v_ref`` in m/s: the initial and the desired speed of the truck."""

    def __post_init__(self) -> None:
        check_numbers(self, ("length", "width", "max_steer", "max_accel", "reference_speed"))
        if self.tractor_length is not None:
            check_numbers(self, ("tractor_length",))
            require(
                self.tractor_length < self.length,
                "TruckConfig",
                "tractor_length",
                self.tractor_length,
                f"expected less than length = {self.length}",
            )
        require(
            self.max_steer < math.pi / 2,
            "TruckConfig",
            "max_steer",
            self.max_steer,
            "expected less than pi/2 rad",
        )

    @property
    def l1(self) -> float:
        """Tractor length and wheelbase ``l_1`` in m."""
        return self.length / 3.0 if self.tractor_length is None else self.tractor_length

    @property
    def l2(self) -> float:
        """Trailer length and wheelbase ``l_2`` in m."""
        return self.length - self.l1


@dataclass(frozen=True)
class CarConfig:
    """Geometry and limits of the cars (kinematic bicycle, state at the car's centre)."""

    length: float = 4.8
    """Length in m."""
    width: float = 1.9
    """Width in m."""
    wheelbase: float = 2.9
    """Wheelbase in m."""
    max_steer: float = 0.5
    """Steering limit in rad (symmetric)."""
    max_accel: float = 4.0
    """Acceleration limit in m/s^2 (symmetric, paper Sec. VI-B)."""

    def __post_init__(self) -> None:
        check_numbers(self, tuple(f.name for f in fields(self)))
        require(
            self.max_steer < math.pi / 2,
            "CarConfig",
            "max_steer",
            self.max_steer,
            "expected less than pi/2 rad",
        )
