"""Vehicle footprints, exact collision tests and off-road tests, vectorised over vehicles.

Every vehicle is two oriented rectangles sharing its reference point: a front part of length
``front_length`` ahead of the reference point along ``theta_1`` and a rear part of length
``rear_length`` behind it along ``theta_2``. For the truck these are the tractor and the
trailer, hinged at the joint; for a car ``theta_2 == theta_1`` and both halves make up one
rectangle centred on the car's reference point. Rectangles are closed sets: touching counts
as a collision.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

CONTACT_TOLERANCE = 1e-9
"""m of rounding within which touching counts as contact (rectangles, road edges)."""


class Footprint(NamedTuple):
    """The footprints of ``V`` vehicles: two hinged rectangles each (module docstring).

    Every field is an array of one common shape, ``(V,)`` for the world; m and rad.
    """

    p_x: np.ndarray
    """Reference point (the truck's joint, a car's centre), m."""
    p_y: np.ndarray
    theta_1: np.ndarray
    """Heading of the front part (the tractor), rad."""
    theta_2: np.ndarray
    """Heading of the rear part (the trailer; ``theta_1`` for a car), rad."""
    front_length: np.ndarray
    """Length ahead of the reference point, m (the tractor's ``l_1``)."""
    rear_length: np.ndarray
    """Length behind it, m (the trailer's ``l_2``)."""
    width: np.ndarray
    """m."""


def part_rectangles(footprint: Footprint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres, unit axes and half sizes of the front and rear rectangles.

    For ``(V,)`` footprints returns, for the ``2V`` rectangles ordered
    ``[front_0, rear_0, front_1, rear_1, ...]``: ``centres (2V, 2)`` in m, ``axes (2V, 2, 2)``
    (row 0 the unit heading, row 1 the unit left normal) and ``half_sizes (2V, 2)`` in m.
    """
    p_x, p_y, theta_1, theta_2, front_length, rear_length, width = footprint
    heading = np.stack([theta_1, theta_2], axis=1).reshape(-1)
    along = np.stack([0.5 * front_length, -0.5 * rear_length], axis=1).reshape(-1)
    half_length = np.stack([0.5 * front_length, 0.5 * rear_length], axis=1).reshape(-1)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    ref_x = np.repeat(p_x, 2)
    ref_y = np.repeat(p_y, 2)
    centres = np.stack([ref_x + along * cos_h, ref_y + along * sin_h], axis=1)
    axes = np.stack([np.stack([cos_h, sin_h], axis=1), np.stack([-sin_h, cos_h], axis=1)], axis=1)
    half_sizes = np.stack([half_length, np.repeat(0.5 * width, 2)], axis=1)
    return centres, axes, half_sizes


def rectangle_corners(centres: np.ndarray, axes: np.ndarray, half_sizes: np.ndarray) -> np.ndarray:
    """Corners ``(R, 4, 2)`` in m of rectangles given as by ``part_rectangles``."""
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    offsets = (signs[None, :, :] * half_sizes[:, None, :]) @ axes  # (R, 4, 2)
    return centres[:, None, :] + offsets


def vehicle_extents(
    footprint: Footprint,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Axis-aligned bounds ``x_min, x_max, y_min, y_max`` in m of each vehicle's footprint.

    Fields of any common shape ``S``; outputs of shape ``S``. Computed in closed form from the
    two rectangles, so it is cheap enough for policies to call every step.
    """
    p_x, p_y, theta_1, theta_2, front_length, rear_length, width = footprint
    half_w = 0.5 * width
    cos_1, sin_1 = np.cos(theta_1), np.sin(theta_1)
    cos_2, sin_2 = np.cos(theta_2), np.sin(theta_2)
    # Extreme points of each part along x and y: the far end's centre plus the half width
    # projected on the axis (|sin| or |cos| of the heading), and likewise at the hinge.
    front_x = p_x + front_length * cos_1
    front_y = p_y + front_length * sin_1
    rear_x = p_x - rear_length * cos_2
    rear_y = p_y - rear_length * sin_2
    wx1, wy1 = half_w * np.abs(sin_1), half_w * np.abs(cos_1)
    wx2, wy2 = half_w * np.abs(sin_2), half_w * np.abs(cos_2)
    x_min = np.minimum(np.minimum(front_x, p_x) - wx1, np.minimum(rear_x, p_x) - wx2)
    x_max = np.maximum(np.maximum(front_x, p_x) + wx1, np.maximum(rear_x, p_x) + wx2)
    y_min = np.minimum(np.minimum(front_y, p_y) - wy1, np.minimum(rear_y, p_y) - wy2)
    y_max = np.maximum(np.maximum(front_y, p_y) + wy1, np.maximum(rear_y, p_y) + wy2)
    return x_min, x_max, y_min, y_max


def rectangles_overlap(
    centres_a: np.ndarray,
    axes_a: np.ndarray,
    half_a: np.ndarray,
    centres_b: np.ndarray,
    axes_b: np.ndarray,
    half_b: np.ndarray,
    tolerance: float = CONTACT_TOLERANCE,
) -> np.ndarray:
    """Separating-axis test for ``P`` pairs of oriented rectangles.

    Inputs are stacked per pair: ``centres (P, 2)``, ``axes (P, 2, 2)``, ``half (P, 2)``.
    Returns ``(P,)`` bool, True where the closed rectangles intersect (touching included, up
    to ``tolerance`` m of rounding).
    """
    delta = centres_b - centres_a  # (P, 2)
    candidate_axes = np.concatenate([axes_a, axes_b], axis=1)  # (P, 4, 2)
    # Projection radius of each rectangle on each axis: sum of |half_k * (e_k . n)|.
    radius_a = np.abs(candidate_axes @ axes_a.transpose(0, 2, 1)) @ half_a[:, :, None]
    radius_b = np.abs(candidate_axes @ axes_b.transpose(0, 2, 1)) @ half_b[:, :, None]
    distance = np.abs(candidate_axes @ delta[:, :, None])
    separated = distance[..., 0] > radius_a[..., 0] + radius_b[..., 0] + tolerance
    return ~separated.any(axis=1)


def vehicle_clearances(footprint: Footprint, pairs: np.ndarray) -> np.ndarray:
    """Clearance ``(P,)`` in m between the vehicles of each of ``pairs (P, 2)`` (indices into
    ``footprint``): the shortest distance between their footprints (tractor and trailer
    rectangles), 0 where they touch or overlap.

    Between two disjoint convex polygons the shortest distance runs from a corner of one to
    an edge of the other, so it is the smallest corner-to-edge distance over the four part
    pairs of two vehicles.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.shape[0] == 0:
        return np.zeros(0)
    centres, axes, half_sizes = part_rectangles(footprint)
    corners = rectangle_corners(centres, axes, half_sizes)  # (2V, 4, 2)
    # every part of the first vehicle against every part of the second: (P, 4) rectangles
    parts_a = (2 * pairs[:, 0, None] + np.array([0, 0, 1, 1])).reshape(-1)
    parts_b = (2 * pairs[:, 1, None] + np.array([0, 1, 0, 1])).reshape(-1)
    overlapping = rectangles_overlap(
        centres[parts_a], axes[parts_a], half_sizes[parts_a],
        centres[parts_b], axes[parts_b], half_sizes[parts_b],
    )  # fmt: skip
    distance = np.minimum(
        _corner_to_edge(corners[parts_a], corners[parts_b]),
        _corner_to_edge(corners[parts_b], corners[parts_a]),
    )
    distance = np.where(overlapping, 0.0, distance)
    return distance.reshape(-1, 4).min(axis=1)


def _corner_to_edge(corners: np.ndarray, polygons: np.ndarray) -> np.ndarray:
    """``(R,)`` smallest distance from any of ``corners (R, 4, 2)`` to any edge of
    ``polygons (R, 4, 2)`` (corners in order around each rectangle)."""
    start = polygons[:, None, :, :]  # (R, 1, 4, 2)
    edge = np.roll(polygons, -1, axis=1)[:, None, :, :] - start
    offset = corners[:, :, None, :] - start  # (R, 4, 4, 2)
    along = np.clip(
        np.sum(offset * edge, axis=-1) / np.maximum(np.sum(edge * edge, axis=-1), 1e-12), 0, 1
    )
    gap = offset - along[..., None] * edge
    return np.sqrt(np.sum(gap * gap, axis=-1)).min(axis=(1, 2))


def colliding_vehicles(
    footprint: Footprint,
    active: np.ndarray,
    extents: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Which of the ``V`` vehicles touch another active vehicle: ``(V,)`` footprints and
    ``active (V,)`` bool in, ``(V,)`` bool out.

    A sweep over the vehicles' axis-aligned bounds (``extents`` from ``vehicle_extents``,
    computed when not given) picks the candidate pairs; the separating-axis test decides
    each pair of their rectangles exactly. In ordinary traffic no bounds overlap and the
    test ends after the sweep.
    """
    num = footprint.p_x.shape[0]
    hit = np.zeros(num, dtype=bool)
    if num < 2:
        return hit
    if extents is None:
        extents = vehicle_extents(footprint)
    x_min, x_max, y_min, y_max = extents
    # Inactive vehicles are moved out of the sweep's way.
    x_min = np.where(active, x_min, np.inf)
    order = np.argsort(x_min, kind="stable")
    sorted_min = x_min[order]
    upper = np.searchsorted(sorted_min, x_max[order], side="right")
    counts = upper - np.arange(1, num + 1)
    counts[~active[order]] = 0
    np.maximum(counts, 0, out=counts)
    total = int(counts.sum())
    if total == 0:
        return hit
    starts = np.repeat(np.arange(num), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    first, second = order[starts], order[starts + 1 + offsets]
    overlap_y = (y_min[first] <= y_max[second]) & (y_min[second] <= y_max[first])
    first, second = first[overlap_y], second[overlap_y]
    if first.size == 0:
        return hit
    centres, axes, half = part_rectangles(footprint)
    # every front/rear part of one vehicle against every part of the other
    parts_a = (2 * first[:, None] + np.array([0, 0, 1, 1])).ravel()
    parts_b = (2 * second[:, None] + np.array([0, 1, 0, 1])).ravel()
    touching = rectangles_overlap(
        *(centres[parts_a], axes[parts_a], half[parts_a]),
        *(centres[parts_b], axes[parts_b], half[parts_b]),
    )
    touching = touching.reshape(-1, 4).any(axis=1)
    hit[first[touching]] = True
    hit[second[touching]] = True
    return hit


def off_road_vehicles(
    y_min: np.ndarray, y_max: np.ndarray, road_width: float, tolerance: float = CONTACT_TOLERANCE
) -> np.ndarray:
    """True where any corner lies beyond the outer lane edges ``y = 0`` or ``y = road_width``."""
    return (y_min < -tolerance) | (y_max > road_width + tolerance)


# -- the compiled contact test --------------------------------------------------------------------
@numba.njit(cache=True)
def footprint_extent(p_x, p_y, theta_1, theta_2, front_length, rear_length, width):
    """``vehicle_extents`` of one vehicle in compiled code (scalars in, ``(x_min, x_max,
    y_min, y_max)`` in m out): the one compiled copy, shared by the contact test and the IDM
    kernel."""
    half_w = 0.5 * width
    cos_1, sin_1 = math.cos(theta_1), math.sin(theta_1)
    cos_2, sin_2 = math.cos(theta_2), math.sin(theta_2)
    front_x = p_x + front_length * cos_1
    front_y = p_y + front_length * sin_1
    rear_x = p_x - rear_length * cos_2
    rear_y = p_y - rear_length * sin_2
    wx1, wy1 = half_w * abs(sin_1), half_w * abs(cos_1)
    wx2, wy2 = half_w * abs(sin_2), half_w * abs(cos_2)
    return (
        min(min(front_x, p_x) - wx1, min(rear_x, p_x) - wx2),
        max(max(front_x, p_x) + wx1, max(rear_x, p_x) + wx2),
        min(min(front_y, p_y) - wy1, min(rear_y, p_y) - wy2),
        max(max(front_y, p_y) + wy1, max(rear_y, p_y) + wy2),
    )


@numba.njit(cache=True)
def _part(state, front_length, rear_length, width, vehicle, rear):
    """Centre, unit axes and half sizes of one part, as ``part_rectangles`` computes them."""
    if rear:
        heading = state[vehicle, 4]
        along, half_length = -0.5 * rear_length[vehicle], 0.5 * rear_length[vehicle]
    else:
        heading = state[vehicle, 3]
        along, half_length = 0.5 * front_length[vehicle], 0.5 * front_length[vehicle]
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    centre_x = state[vehicle, 0] + along * cos_h
    centre_y = state[vehicle, 1] + along * sin_h
    return centre_x, centre_y, cos_h, sin_h, half_length, 0.5 * width[vehicle]


@numba.njit(cache=True)
def _parts_touch(a, b, tolerance):
    """The separating-axis test of ``rectangles_overlap`` for one pair of parts."""
    ax, ay, ac, as_, ah0, ah1 = a
    bx, by, bc, bs, bh0, bh1 = b
    dx, dy = bx - ax, by - ay
    # the four candidate axes: each rectangle's heading and left normal
    axes = ((ac, as_), (-as_, ac), (bc, bs), (-bs, bc))
    for n0, n1 in axes:
        radius_a = abs(n0 * ac + n1 * as_) * ah0 + abs(n0 * -as_ + n1 * ac) * ah1
        radius_b = abs(n0 * bc + n1 * bs) * bh0 + abs(n0 * -bs + n1 * bc) * bh1
        if abs(n0 * dx + n1 * dy) > radius_a + radius_b + tolerance:
            return False
    return True


@numba.njit(cache=True)
def contacts_kernel(state, front_length, rear_length, width, active, road_width, tolerance):
    """Compiled ``colliding_vehicles`` and ``off_road_vehicles`` in one pass: the world's
    ``state (V, 5)`` and ``(V,)`` sizes in, ``(collided, off_road)`` ``(V,)`` bool out (off
    road only for ``active`` vehicles).

    The same sweep over the axis-aligned bounds (``footprint_extent``, stable sort) and the
    same separating-axis test per pair of parts as the numpy functions, which stay the
    reference it is tested against.
    """
    num = state.shape[0]
    x_min, x_max = np.empty(num), np.empty(num)
    y_min, y_max = np.empty(num), np.empty(num)
    off_road = np.zeros(num, dtype=np.bool_)
    for i in range(num):
        x_min[i], x_max[i], y_min[i], y_max[i] = footprint_extent(
            state[i, 0],
            state[i, 1],
            state[i, 3],
            state[i, 4],
            front_length[i],
            rear_length[i],
            width[i],
        )
        off_road[i] = active[i] and (y_min[i] < -tolerance or y_max[i] > road_width + tolerance)
    hit = np.zeros(num, dtype=np.bool_)
    key = np.where(active, x_min, np.inf)
    order = np.argsort(key, kind="mergesort")
    for first in range(num):
        i = order[first]
        if not active[i]:
            break  # the inactive vehicles sort last
        for second in range(first + 1, num):
            j = order[second]
            if key[j] > x_max[i]:
                break
            if not (y_min[i] <= y_max[j] and y_min[j] <= y_max[i]):
                continue
            for rear_i in (False, True):
                part_i = _part(state, front_length, rear_length, width, i, rear_i)
                for rear_j in (False, True):
                    part_j = _part(state, front_length, rear_length, width, j, rear_j)
                    if _parts_touch(part_i, part_j, tolerance):
                        hit[i] = True
                        hit[j] = True
    return hit, off_road
