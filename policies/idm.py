"""Cooperative IDM traffic: longitudinal IDM with yielding to the truck, lane-centre keeping.

Longitudinal (Treiber's IDM, exponent ``delta = 4``)::

    a_idm = a (1 - (v / v0)^delta - (s* / s)^2),   s* = s0 + max(0, v T + v dv / (2 sqrt(a b)))

with ``s`` the bumper-to-bumper gap to the leader and ``dv = v - v_leader``; without a leader
the interaction term is dropped. The leader is the nearest vehicle ahead (by footprint
middle) in this car's lane. A car is in a lane when its footprint overlaps it laterally. The
truck is in a lane, for the cars of that lane, once its joint (its reference point) is in
it, or when it overlaps the lane and is entirely ahead of the car (its rear ahead of the
car's front: plain car following). So a truck that only leans over the marker beside a car
is not that car's leader; gaps use the true footprints (behind the truck the gap ends at the
trailer's rear).

Yielding (the cooperative part, after Brito et al. 2022 and Bouton et al. 2019): when the
truck is in an adjacent lane and its front is ahead of this car's front, its intention to
enter this car's lane is ::

    iota = clip((e_start - e) / band, 0, 1)

with ``e`` the distance in m from the truck's near edge to the marker between the two lanes
(positive while outside, negative once the edge is over it), ``e_start = reaction_start``
and ``band = reaction_band``: 0 while the truck drives centred in its lane (its edge is
``(lane_width - width) / 2`` from the marker, more than ``e_start``), growing with its lean.
The car yields, taking the truck as a virtual leader (gap = truck rear minus car front,
floored at ``min_gap``) and the smaller of the two IDM accelerations, only when ::

    iota > 1 - c

So ``c = 1`` yields as soon as the truck's edge enters the band, and ``c = 0`` never yields
to a lean: it reacts to the truck only once the truck is in its lane (above), by plain IDM.
The intention is monotone in the lean.

Lateral: the reference point is steered to its lane centre with a heading set-point
``theta_ref = -atan(lateral_gain * e_y / max(v, 1))`` and ``delta = heading_gain *
(theta_ref - theta)``. Cars never change lanes.

Everything is vectorised over the acting vehicles (``act_batch`` and ``world_controls``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import numba
import numpy as np

from marl_highway.config import RoadConfig
from marl_highway.drivers import DRIVER, DRIVER_FIELDS, DriverParams
from marl_highway.dynamics import rk4_vehicles
from marl_highway.geometry import Footprint, footprint_extent, vehicle_extents
from marl_highway.validation import check_numbers
from marl_highway.world import OBS, World, observation_table, table_arguments, table_kernel


@dataclass(frozen=True)
class IDMConfig:
    """Tuning of the cooperative IDM that is not a per-driver parameter."""

    reaction_start: float = 0.5
    """``e_start`` in m: distance from the truck's near edge to the marker at which the
    intention starts to grow (just inside the edge of a truck centred in a 3.75 m lane)."""
    reaction_band: float = 1.5
    """``band`` in m over which the intention grows from 0 to 1 (it is 1/3 with the edge on
    the marker)."""
    min_gap: float = 0.1
    """Floor in m on the gap to a virtual leader that is already alongside."""
    accel_limit: float = 4.0
    """The commanded acceleration is clipped to +-accel_limit m/s^2 (the physical limit)."""
    lateral_gain: float = 0.5
    """1/s gain from lateral error to heading set-point (times speed)."""
    heading_gain: float = 1.0
    """Gain from heading error (rad) to steering angle (rad)."""

    def __post_init__(self) -> None:
        check_numbers(self, tuple(f.name for f in fields(self)))


def idm_acceleration(
    speed: np.ndarray,
    gap: np.ndarray,
    leader_speed: np.ndarray,
    has_leader: np.ndarray,
    driver: np.ndarray,
) -> np.ndarray:
    """IDM acceleration (m/s^2) for ``B`` vehicles; ``driver (B, 6)`` in ``DRIVER_FIELDS``
    order."""
    v0, headway, s0, a_max, b = (
        driver[:, DRIVER[name]]
        for name in ("desired_speed", "time_headway", "jam_distance", "max_accel", "comfort_decel")
    )
    free = 1.0 - (speed / np.maximum(v0, 1e-3)) ** DriverParams.EXPONENT
    desired_gap = s0 + np.maximum(
        0.0,
        speed * headway
        + speed * (speed - leader_speed) / (2.0 * np.sqrt(np.maximum(a_max * b, 1e-9))),
    )
    interaction = np.where(has_leader, (desired_gap / np.maximum(gap, 1e-3)) ** 2, 0.0)
    return a_max * (free - interaction)


def truck_intention(edge_distance: np.ndarray, config: IDMConfig) -> np.ndarray:
    """The truck's intention ``iota`` in [0, 1] (same shape as ``edge_distance``) to enter a
    lane whose marker its near edge is ``edge_distance`` m from (module docstring)."""
    return np.clip((config.reaction_start - edge_distance) / config.reaction_band, 0.0, 1.0)


def cooperative_idm_controls(
    scene: np.ndarray,
    self_index: np.ndarray,
    driver: np.ndarray,
    road: RoadConfig,
    config: IDMConfig,
    cooperative: bool = True,
    reference: bool = False,
) -> np.ndarray:
    """Controls ``(B, 2)`` ``[delta, a]`` of ``B`` acting vehicles.

    ``scene (S, V, F)`` holds observation rows (``marl_highway.world.OBSERVATION_FIELDS``);
    ``S`` is 1 when all acting vehicles share one scene (the world's table) or ``B`` (one
    observation each). ``self_index (B,)`` is each acting vehicle's row in its scene and
    ``driver (B, 6)`` its driver parameters. With ``cooperative=False`` nobody yields.

    Runs the compiled kernel (``idm_kernel``); ``reference=True`` runs the numpy
    implementation of the same law instead (kept to check the kernel against and to
    benchmark it; the two agree to rounding, about 1e-15 m/s^2).
    """
    if reference:
        return cooperative_idm_controls_reference(
            scene, self_index, driver, road, config, cooperative
        )
    return idm_kernel(
        np.ascontiguousarray(scene, dtype=np.float64),
        np.ascontiguousarray(self_index, dtype=np.int64),
        np.ascontiguousarray(driver, dtype=np.float64),
        *kernel_parameters(road, config),
        cooperative,
    )


def kernel_parameters(road: RoadConfig, config: IDMConfig) -> tuple[float, ...]:
    """The scalar arguments of ``idm_kernel`` after ``scene, self_index, driver``."""
    return (
        float(road.lane_width),
        int(road.num_lanes),
        float(config.reaction_start),
        float(config.reaction_band),
        float(config.min_gap),
        float(config.accel_limit),
        float(config.lateral_gain),
        float(config.heading_gain),
    )


_PRESENT, _IS_TRUCK = OBS["present"], OBS["is_truck"]
_PX, _PY, _VX, _TH1, _TH2 = (OBS[n] for n in ("p_x", "p_y", "v_x", "theta_1", "theta_2"))
_FRONT, _REAR, _WIDTH = OBS["front_length"], OBS["rear_length"], OBS["width"]
_V0, _T, _S0, _A, _B = (
    DRIVER[n]
    for n in ("desired_speed", "time_headway", "jam_distance", "max_accel", "comfort_decel")
)
_C = DRIVER["cooperativeness"]
_EXPONENT = DriverParams.EXPONENT


@numba.njit(cache=True)
def _idm(speed, gap, leader_speed, has_leader, v0, headway, s0, a_max, b):
    free = 1.0 - (speed / max(v0, 1e-3)) ** _EXPONENT
    desired = s0 + max(
        0.0,
        speed * headway + speed * (speed - leader_speed) / (2.0 * math.sqrt(max(a_max * b, 1e-9))),
    )
    interaction = (desired / max(gap, 1e-3)) ** 2 if has_leader else 0.0
    return a_max * (free - interaction)


@numba.njit(cache=True)
def _lane_of(p_y, lane_width, num_lanes):
    return min(max(math.floor(p_y / lane_width), 0.0), num_lanes - 1.0)


@numba.njit(cache=True)
def idm_kernel(
    scene,
    self_index,
    driver,
    lane_width,
    num_lanes,
    reaction_start,
    reaction_band,
    min_gap,
    accel_limit,
    lateral_gain,
    heading_gain,
    cooperative,
):
    """The compiled cooperative IDM law (module docstring): ``scene (S, V, F)``,
    ``self_index (B,)``, ``driver (B, 6)`` -> controls ``(B, 2)``; scalars as returned by
    ``kernel_parameters``. Loops over the acting vehicles and the rows of their scene."""
    num_scenes, num_rows = scene.shape[0], scene.shape[1]
    batch = self_index.shape[0]
    extents = np.empty((num_scenes, 4, num_rows))
    for k in range(num_scenes):
        for j in range(num_rows):
            row = scene[k, j]
            extent = footprint_extent(
                row[_PX], row[_PY], row[_TH1], row[_TH2], row[_FRONT], row[_REAR], row[_WIDTH]
            )
            for side in range(4):
                extents[k, side, j] = extent[side]
    # Rows in the order of their rear ends, per scene, and the trucks' rows: a leader
    # search then starts near the acting vehicle and stops once no row can be nearer.
    # Stable, so that among equal gaps the first row wins, as in a scan in row order.
    order = np.empty((num_scenes, num_rows), dtype=np.int64)
    sorted_rear = np.empty((num_scenes, num_rows))
    trucks = np.full((num_scenes, num_rows), -1, dtype=np.int64)
    num_trucks = np.zeros(num_scenes, dtype=np.int64)
    longest = np.zeros(num_scenes)
    for k in range(num_scenes):
        order[k] = np.argsort(extents[k, 0], kind="mergesort")
        sorted_rear[k] = extents[k, 0][order[k]]
        for j in range(num_rows):
            if scene[k, j, _PRESENT] > 0.5:
                longest[k] = max(longest[k], extents[k, 1, j] - extents[k, 0, j])
                if scene[k, j, _IS_TRUCK] > 0.5:
                    trucks[k, num_trucks[k]] = j
                    num_trucks[k] += 1
    controls = np.empty((batch, 2))
    for b in range(batch):
        k = 0 if num_scenes == 1 else b
        me = self_index[b]
        x_min, x_max, y_min, y_max = extents[k, 0], extents[k, 1], extents[k, 2], extents[k, 3]
        own = scene[k, me]
        speed = own[_VX]
        own_front = x_max[me]
        own_middle = 0.5 * (x_min[me] + own_front)
        lane = _lane_of(own[_PY], lane_width, num_lanes)
        lane_low = lane * lane_width
        lane_high = lane_low + lane_width
        gap = np.inf
        leader = 0
        # a row whose middle is ahead of ours has its rear beyond our middle less half the
        # longest footprint (1 m of slack for rounding)
        lowest = own_middle - 0.5 * longest[k] - 1.0
        start = np.searchsorted(sorted_rear[k], lowest)
        for position in range(start, num_rows):
            j = order[k, position]
            if x_min[j] - own_front >= gap:
                break  # every later row starts at least as far ahead
            other = scene[k, j]
            if j == me or not other[_PRESENT] > 0.5:
                continue
            if not (y_max[j] > lane_low and y_min[j] < lane_high):
                continue
            if other[_IS_TRUCK] > 0.5 and not (
                _lane_of(other[_PY], lane_width, num_lanes) == lane or x_min[j] > own_front
            ):
                continue
            if 0.5 * (x_min[j] + x_max[j]) > own_middle and x_min[j] - own_front < gap:
                gap = x_min[j] - own_front
                leader = j
        d = driver[b]
        has_leader = gap < np.inf
        accel = _idm(
            speed, max(gap, min_gap), scene[k, leader, _VX], has_leader,
            d[_V0], d[_T], d[_S0], d[_A], d[_B],
        )  # fmt: skip
        for t in range(num_trucks[k] if cooperative else 0):
            truck = trucks[k, t]
            if truck == me:
                continue
            truck_lane = _lane_of(scene[k, truck, _PY], lane_width, num_lanes)
            from_left = truck_lane == lane + 1.0
            from_right = truck_lane == lane - 1.0
            if from_left:
                edge = y_min[truck] - lane_high
            else:
                edge = lane_low - y_max[truck]
            intention = min(max((reaction_start - edge) / reaction_band, 0.0), 1.0)
            if (from_left or from_right) and x_max[truck] > own_front and intention > 1.0 - d[_C]:
                virtual = _idm(
                    speed, max(x_min[truck] - own_front, min_gap), scene[k, truck, _VX], True,
                    d[_V0], d[_T], d[_S0], d[_A], d[_B],
                )  # fmt: skip
                accel = min(accel, virtual)
        lateral_error = own[_PY] - (lane + 0.5) * lane_width
        heading_ref = -math.atan(lateral_gain * lateral_error / max(speed, 1.0))
        controls[b, 0] = heading_gain * (heading_ref - own[_TH1])
        controls[b, 1] = min(max(accel, -accel_limit), accel_limit)
    return controls


@numba.njit(cache=True)
def world_idm_kernel(
    state,
    front_length,
    rear_length,
    width,
    wheelbase,
    world_driver,
    alive,
    num_trucks,
    slots,
    driver,
    lane_width,
    num_lanes,
    reaction_start,
    reaction_band,
    min_gap,
    accel_limit,
    lateral_gain,
    heading_gain,
    cooperative,
):
    """``CooperativeIDMPolicy.act_world`` in one compiled call: the world's arrays to its
    observation table (``table_kernel``, the same table as ``observation_table``) and
    ``idm_kernel`` on it for the vehicles ``slots (B,)`` with ``driver (B, 6)``."""
    table = table_kernel(
        state, front_length, rear_length, width, wheelbase, world_driver, alive, num_trucks
    )
    return idm_kernel(
        table.reshape((1, table.shape[0], table.shape[1])), slots, driver, lane_width,
        num_lanes, reaction_start, reaction_band, min_gap, accel_limit, lateral_gain,
        heading_gain, cooperative,
    )  # fmt: skip


def cooperative_idm_controls_reference(
    scene: np.ndarray,
    self_index: np.ndarray,
    driver: np.ndarray,
    road: RoadConfig,
    config: IDMConfig,
    cooperative: bool = True,
) -> np.ndarray:
    """The numpy implementation of ``cooperative_idm_controls`` (the reference path)."""
    batch = self_index.shape[0]
    rows = np.arange(batch)
    if scene.shape[0] == 1:
        scene = scene[0]  # one shared scene: 1-D columns broadcast against (B, 1)
    num_rows = scene.shape[-2]
    # field-major copy: every column below is then contiguous, which numpy handles faster
    scene = np.ascontiguousarray(np.moveaxis(scene, -1, 0))
    present = scene[OBS["present"]] > 0.5
    p_x, p_y = scene[OBS["p_x"]], scene[OBS["p_y"]]
    speed_all = scene[OBS["v_x"]]
    theta_1, theta_2 = scene[OBS["theta_1"]], scene[OBS["theta_2"]]
    x_min, x_max, y_min, y_max = vehicle_extents(
        Footprint(
            p_x,
            p_y,
            theta_1,
            theta_2,
            scene[OBS["front_length"]],
            scene[OBS["rear_length"]],
            scene[OBS["width"]],
        )
    )

    def pick(values: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Each acting vehicle's entry ``index`` of its scene's ``values``."""
        return values[index] if values.ndim == 1 else values[rows, index]

    def own(values: np.ndarray) -> np.ndarray:
        return pick(values, self_index)

    speed = own(speed_all)
    own_front = own(x_max)
    own_middle = 0.5 * (own(x_min) + own_front)
    lane = road.lane_of(own(p_y))
    lane_low = lane * road.lane_width
    lane_high = lane_low + road.lane_width

    is_self = np.arange(num_rows)[None, :] == self_index[:, None]
    others = present & ~is_self  # broadcasts to (B, V)
    in_lane = others & (y_max > lane_low[:, None]) & (y_min < lane_high[:, None])
    is_truck = present & (scene[OBS["is_truck"]] > 0.5) & ~is_self
    # the truck leads a car once its joint is in the car's lane, or when entirely ahead of it
    truck_leads = (road.lane_of(p_y) == lane[:, None]) | (x_min > own_front[:, None])
    in_lane &= ~is_truck | truck_leads
    ahead = in_lane & (0.5 * (x_min + x_max) > own_middle[:, None])
    gaps = np.where(ahead, x_min - own_front[:, None], np.inf)
    leader = np.argmin(gaps, axis=1)
    gap = gaps[rows, leader]
    has_leader = np.isfinite(gap)
    leader_speed = pick(speed_all, leader)
    accel = idm_acceleration(
        speed, np.maximum(gap, config.min_gap), leader_speed, has_leader, driver
    )

    # the r-th other truck of each acting vehicle's scene, for r = 0, 1, ...: a car yields
    # to every truck that signals, taking the smallest acceleration
    truck_rank = np.cumsum(is_truck, axis=1) * is_truck
    for rank in range(1, int(truck_rank.max(initial=0)) + 1 if cooperative else 1):
        is_ranked = truck_rank == rank
        truck_row = np.argmax(is_ranked, axis=1)
        has_truck = is_ranked[rows, truck_row]

        def truck(values: np.ndarray, truck_row=truck_row) -> np.ndarray:
            return pick(values, truck_row)

        truck_lane = road.lane_of(truck(p_y))
        from_left = truck_lane == lane + 1
        from_right = truck_lane == lane - 1
        edge_distance = np.where(
            from_left, truck(y_min) - lane_high, lane_low - truck(y_max)
        )  # e of the module docstring; <= 0 once the truck crosses the line
        intention = truck_intention(edge_distance, config)
        cooperativeness = driver[:, DRIVER["cooperativeness"]]
        yields = (
            has_truck
            & (from_left | from_right)
            & (truck(x_max) > own_front)
            & (intention > 1.0 - cooperativeness)
        )
        if yields.any():
            virtual_gap = np.maximum(truck(x_min) - own_front, config.min_gap)
            accel_virtual = idm_acceleration(speed, virtual_gap, truck(speed_all), yields, driver)
            accel = np.where(yields, np.minimum(accel, accel_virtual), accel)

    lateral_error = own(p_y) - (lane + 0.5) * road.lane_width
    heading_ref = -np.arctan(config.lateral_gain * lateral_error / np.maximum(speed, 1.0))
    steer = config.heading_gain * (heading_ref - own(theta_1))
    controls = np.empty((batch, 2))
    controls[:, 0] = steer
    controls[:, 1] = np.minimum(np.maximum(accel, -config.accel_limit), config.accel_limit)
    return controls


@dataclass(frozen=True)
class CooperativeIDMPolicy:
    """A car driven by cooperative IDM (see the module docstring).

    Stateless and picklable. The driver parameters are read from the agent's own observation
    row (the env puts each car's own parameters there) unless ``driver`` fixes them. One
    instance can drive every car; ``act_batch`` drives many at once.
    """

    road: RoadConfig = field(default_factory=RoadConfig)
    config: IDMConfig = field(default_factory=IDMConfig)
    driver: DriverParams | None = None
    cooperative: bool = True

    def reset(self, seed: int | None = None) -> None:
        """Nothing to forget: the policy is a pure function of the observation."""

    @cached_property
    def kernel_parameters(self) -> tuple[float, ...]:
        """``kernel_parameters(road, config)``, computed once (the fields are frozen)."""
        return kernel_parameters(self.road, self.config)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """``[delta (rad), a (m/s^2)]`` for one ``(K + 1, F)`` observation."""
        return self.act_batch(np.asarray(observation)[None])[0]

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """``(B, 2)`` controls for ``(B, K + 1, F)`` observations (row 0 is the agent)."""
        scene = np.asarray(observations, dtype=np.float64)
        if self.driver is None:
            driver = scene[:, 0, OBS["desired_speed"] :]
        else:
            driver = np.broadcast_to(self.driver.as_array(), (scene.shape[0], len(DRIVER_FIELDS)))
        self_index = np.zeros(scene.shape[0], dtype=np.int64)
        return cooperative_idm_controls(
            scene, self_index, driver, self.road, self.config, self.cooperative
        )

    def act_world(
        self, world: World, slots: np.ndarray, driver: np.ndarray | None = None
    ) -> np.ndarray:
        """``(len(slots), 2)`` controls of the vehicles ``slots`` straight from ``world``:
        the same law as ``act_batch`` on their full-roster observations (up to the
        observations' float32 rounding), without building them. ``driver (len(slots), 6)``
        overrides the driver parameters."""
        slots = np.asarray(slots, dtype=np.int64)
        if driver is None and self.driver is None:
            driver = world.driver[slots]
        elif driver is None:
            driver = np.broadcast_to(self.driver.as_array(), (slots.size, len(DRIVER_FIELDS)))
        return world_idm_kernel(
            *table_arguments(world),
            slots,
            np.ascontiguousarray(driver, dtype=np.float64),
            *self.kernel_parameters,
            self.cooperative,
        )

    def rollout(
        self,
        world: World,
        slots: np.ndarray,
        pinned_slots: np.ndarray,
        pinned_states: np.ndarray,
        noise: np.ndarray,
        dt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The vehicles ``slots (M,)`` driven by this policy for ``N`` steps of ``dt`` s in
        compiled code (``rollout_kernel``), the vehicles ``pinned_slots (P,)`` (the ego truck,
        other trucks) put on ``pinned_states (N, P, 5)``, with ``noise (N, M)`` added to the
        accelerations. Returns states ``(N + 1, M, 4)`` and controls ``(N, M, 2)``; ``world``
        is left unchanged."""
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        if self.driver is None:
            driver = world.driver[slots]
        else:
            driver = np.broadcast_to(self.driver.as_array(), (slots.size, len(DRIVER_FIELDS)))
        return rollout_kernel(
            observation_table(world),
            world.state.copy(),
            world.alive,
            slots,
            np.ascontiguousarray(driver, dtype=np.float64),
            np.ascontiguousarray(pinned_slots, dtype=np.int64),
            np.ascontiguousarray(pinned_states, dtype=np.float64),
            np.ascontiguousarray(noise, dtype=np.float64),
            world.max_steer,
            world.max_accel,
            world.wheelbase,
            world.rear_length,
            float(dt),
            world.num_trucks,
            *self.kernel_parameters,
            self.cooperative,
        )


def world_controls(
    world: World,
    slots: np.ndarray,
    config: IDMConfig | None = None,
    driver: np.ndarray | None = None,
) -> np.ndarray:
    """Cooperative IDM controls ``(len(slots), 2)`` straight from the world's arrays.

    The same law as ``CooperativeIDMPolicy`` on full-roster observations, without building
    one observation per vehicle: the fast path for simulation and prediction. ``driver
    (len(slots), 6)`` overrides the world's driver parameters (e.g. for the truck's row).
    """
    config = IDMConfig() if config is None else config
    return CooperativeIDMPolicy(road=world.road, config=config).act_world(world, slots, driver)


def keep_lane_truck_policy(road: RoadConfig, reference_speed: float) -> CooperativeIDMPolicy:
    """The baseline truck: IDM behind its leader in its own lane at ``reference_speed`` m/s.

    Enough to run whole episodes before the MPC exists; it never changes lane, so it never
    succeeds at the forced lane change.
    """
    driver = DriverParams(
        desired_speed=reference_speed,
        time_headway=1.5,
        jam_distance=3.0,
        max_accel=1.0,
        comfort_decel=2.0,
        cooperativeness=0.0,
    )
    return CooperativeIDMPolicy(road=road, driver=driver, cooperative=False)


@numba.njit(cache=True)
def rollout_kernel(
    table,
    state,
    alive,
    slots,
    driver,
    pinned_slots,
    pinned_states,
    noise,
    max_steer,
    max_accel,
    wheelbase,
    rear_length,
    dt,
    num_trucks,
    lane_width,
    num_lanes,
    reaction_start,
    reaction_band,
    min_gap,
    accel_limit,
    lateral_gain,
    heading_gain,
    cooperative,
):
    """Cooperative-IDM traffic rolled forward in compiled code along given trajectories: at
    each of the ``N`` steps the vehicles ``pinned_slots (P,)`` (the ego truck first) are put on
    ``pinned_states[k] (P, 5)``,
    the cars ``slots (M,)`` act by ``idm_kernel`` on the world's table, ``noise[k] (M,)`` is
    added to their accelerations, which are then kept within their ``max_accel``, and every
    vehicle moves by ``rk4_vehicles`` (controls clipped to its limits; dead vehicles stay).

    ``table (V, F)`` is ``observation_table(world)``, ``state (V, 5)``, ``alive (V,)`` the
    world's; both are updated in place. Returns the cars' states ``(N + 1, M, 4)`` and
    controls ``(N, M, 2)``: the same numbers as stepping ``step_world(..., detect=False)``
    with ``cooperative_idm_controls`` in Python (to rounding).
    """
    horizon, count = pinned_states.shape[0], slots.shape[0]
    num = state.shape[0]
    states = np.empty((horizon + 1, count, 4))
    inputs = np.empty((horizon, count, 2))
    for m in range(count):
        for c in range(4):
            states[0, m, c] = state[slots[m], c]
    scene = table.reshape((1, table.shape[0], table.shape[1]))
    actions = np.zeros((num, 2))
    for k in range(horizon):
        for p in range(pinned_slots.shape[0]):
            for c in range(5):
                state[pinned_slots[p], c] = pinned_states[k, p, c]
        for i in range(num):
            if alive[i]:
                for c in range(5):
                    scene[0, i, _PX + c] = state[i, c]
        controls = idm_kernel(
            scene, slots, driver, lane_width, num_lanes, reaction_start, reaction_band,
            min_gap, accel_limit, lateral_gain, heading_gain, cooperative,
        )  # fmt: skip
        for m in range(count):
            i = slots[m]
            accel = controls[m, 1] + noise[k, m]
            controls[m, 1] = min(max(accel, -max_accel[i]), max_accel[i])
            inputs[k, m, 0] = controls[m, 0]
            inputs[k, m, 1] = controls[m, 1]
            actions[i, 0] = min(max(controls[m, 0], -max_steer[i]), max_steer[i])
            actions[i, 1] = controls[m, 1]
        moved = rk4_vehicles(state, actions, wheelbase, rear_length, dt, num_trucks)
        for i in range(num):
            if alive[i]:
                for c in range(5):
                    state[i, c] = moved[i, c]
        for m in range(count):
            for c in range(4):
                states[k + 1, m, c] = state[slots[m], c]
    return states, inputs
