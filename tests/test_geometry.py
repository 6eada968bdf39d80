"""Footprints, separating-axis collision tests and off-road tests."""

from __future__ import annotations

import itertools

import numpy as np

from marl_highway.config import CarConfig, TruckConfig
from marl_highway.geometry import (
    Footprint,
    colliding_vehicles,
    off_road_vehicles,
    part_rectangles,
    rectangle_corners,
    vehicle_extents,
)

TRUCK = TruckConfig()
CAR = CarConfig()


def vehicles(rows):
    """A ``Footprint`` from rows (x, y, theta_1, theta_2, front, rear, width)."""
    table = np.array(rows, dtype=float)
    return Footprint(*(table[:, k] for k in range(7)))


def car(x, y, theta=0.0):
    return (x, y, theta, theta, CAR.length / 2, CAR.length / 2, CAR.width)


def truck(x, y, theta_1=0.0, theta_2=0.0):
    return (x, y, theta_1, theta_2, TRUCK.l1, TRUCK.l2, TRUCK.width)


def collide(*rows):
    arrays = vehicles(rows)
    return colliding_vehicles(arrays, np.ones(len(rows), dtype=bool))


# -- slow reference: convex polygons intersect iff an edge crosses or one contains a vertex --
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _inside(point, polygon):
    signs = [_cross(polygon[i], polygon[(i + 1) % 4], point) for i in range(4)]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


def _segments_cross(p1, p2, q1, q2):
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0)


def polygons_intersect(a, b):
    if any(_inside(p, b) for p in a) or any(_inside(p, a) for p in b):
        return True
    return any(
        _segments_cross(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4])
        for i in range(4)
        for j in range(4)
    )


def reference_collisions(rows):
    arrays = vehicles(rows)
    corners = rectangle_corners(*part_rectangles(arrays)).tolist()
    hit = np.zeros(len(rows), dtype=bool)
    for i, j in itertools.combinations(range(len(rows)), 2):
        parts_i, parts_j = corners[2 * i : 2 * i + 2], corners[2 * j : 2 * j + 2]
        if any(polygons_intersect(p, q) for p in parts_i for q in parts_j):
            hit[i] = hit[j] = True
    return hit


def test_car_footprint_is_one_rectangle_centred_on_the_reference_point():
    corners = rectangle_corners(*part_rectangles(vehicles([car(10.0, 2.0)])))
    xs, ys = corners[..., 0], corners[..., 1]
    np.testing.assert_allclose([xs.min(), xs.max()], [10.0 - CAR.length / 2, 10.0 + CAR.length / 2])
    np.testing.assert_allclose([ys.min(), ys.max()], [2.0 - CAR.width / 2, 2.0 + CAR.width / 2])


def test_truck_tractor_ahead_of_the_joint_and_trailer_behind():
    x_min, x_max, y_min, y_max = vehicle_extents(vehicles([truck(0.0, 5.0)]))
    np.testing.assert_allclose([x_min[0], x_max[0]], [-TRUCK.l2, TRUCK.l1])
    np.testing.assert_allclose([y_min[0], y_max[0]], [5.0 - TRUCK.width / 2, 5.0 + TRUCK.width / 2])


def test_extents_equal_the_corner_bounds_for_any_angles():
    rng = np.random.default_rng(0)
    rows = [truck(*rng.uniform([-5, 0, -0.6, -0.6], [5, 10, 0.6, 0.6])) for _ in range(50)]
    arrays = vehicles(rows)
    corners = rectangle_corners(*part_rectangles(arrays)).reshape(50, 8, 2)
    x_min, x_max, y_min, y_max = vehicle_extents(arrays)
    np.testing.assert_allclose(x_min, corners[..., 0].min(axis=1), atol=1e-12)
    np.testing.assert_allclose(x_max, corners[..., 0].max(axis=1), atol=1e-12)
    np.testing.assert_allclose(y_min, corners[..., 1].min(axis=1), atol=1e-12)
    np.testing.assert_allclose(y_max, corners[..., 1].max(axis=1), atol=1e-12)


def test_touching_cars_collide_and_separated_cars_do_not():
    assert collide(car(0.0, 0.0), car(CAR.length, 0.0)).all()  # bumper to bumper, gap 0
    assert not collide(car(0.0, 0.0), car(CAR.length + 1e-6, 0.0)).any()
    assert collide(car(0.0, 0.0), car(2.0, 1.0)).all()  # overlapping
    assert not collide(car(0.0, 1.875), car(0.0, 5.625)).any()  # side by side in two lanes


def test_rotated_cars_use_the_exact_shape_not_the_bounding_box():
    # Two cars at 45 degrees whose bounding boxes overlap but whose bodies do not.
    a = car(0.0, 0.0, np.pi / 4)
    b = car(3.2, -3.2, np.pi / 4)
    assert not collide(a, b).any()
    x_min, x_max, y_min, y_max = vehicle_extents(vehicles([a, b]))
    assert x_max[0] > x_min[1] and y_min[0] < y_max[1]  # the boxes do overlap


def test_jack_knifed_trailer_hits_a_car_the_tractor_clears():
    lane_width = 3.75
    car_beside = car(-8.0, 0.5 * lane_width)  # in the right lane, beside the trailer
    straight = truck(0.0, 1.5 * lane_width)
    jack_knifed = truck(0.0, 1.5 * lane_width, 0.0, 0.35)  # trailer swung towards the right
    assert not collide(straight, car_beside).any()
    assert collide(jack_knifed, car_beside).all()
    # the tractor alone would not touch it
    arrays = vehicles([jack_knifed, car_beside])
    corners = rectangle_corners(*part_rectangles(arrays)).tolist()
    assert not polygons_intersect(corners[0], corners[2])
    assert polygons_intersect(corners[1], corners[2])


def test_tractor_and_trailer_of_one_truck_never_collide_with_each_other():
    assert not collide(truck(0.0, 5.0, 0.3, -0.3)).any()


def test_inactive_vehicles_are_ignored():
    arrays = vehicles([car(0.0, 0.0), car(1.0, 0.0), car(30.0, 0.0)])
    hit = colliding_vehicles(arrays, np.array([True, False, True]))
    assert not hit.any()


def test_vectorised_test_matches_the_slow_reference_on_random_boxes():
    rng = np.random.default_rng(42)
    total_hits = 0
    for _ in range(60):
        count = int(rng.integers(2, 9))
        rows = []
        for _ in range(count):
            x, y = rng.uniform(0, 25), rng.uniform(0, 8)
            if rng.random() < 0.3:
                rows.append(truck(x, y, *rng.uniform(-0.8, 0.8, size=2)))
            else:
                rows.append(car(x, y, rng.uniform(-np.pi, np.pi)))
        expected = reference_collisions(rows)
        np.testing.assert_array_equal(collide(*rows), expected)
        total_hits += int(expected.sum())
    assert total_hits > 20  # the sample exercises both outcomes


def test_off_road_is_any_corner_beyond_the_outer_edges():
    road_width = 11.25
    rows = [car(0.0, 0.95), car(0.0, 0.94), car(0.0, road_width - 0.95), truck(0.0, 5.0, 0.3, 0.3)]
    _, _, y_min, y_max = vehicle_extents(vehicles(rows))
    off = off_road_vehicles(y_min, y_max, road_width)
    assert off.tolist() == [False, True, False, False]


def test_the_compiled_contact_test_equals_the_numpy_reference():
    import marl_highway
    from marl_highway.world import contacts

    env = marl_highway.parallel_env(num_cars=30, num_lanes=4)
    env.reset(seed=0)
    world = env.world
    rng = np.random.default_rng(7)
    touching = 0
    for trial in range(300):
        state = world.state.copy()
        # packed and turned: many bounding boxes overlap, some parts touch, some leave the road
        state[:, 0] = rng.uniform(0.0, 40.0 + trial / 3, world.num_vehicles)
        state[:, 1] = rng.uniform(-1.0, world.road.width + 1.0, world.num_vehicles)
        state[:, 3] = rng.normal(0.0, 0.3, world.num_vehicles)
        state[:, 4] = state[:, 3] + rng.normal(0.0, 0.2, world.num_vehicles)
        state[1:, 4] = state[1:, 3]
        active = rng.random(world.num_vehicles) < 0.9
        compiled = contacts(world, state, active)
        reference = contacts(world, state, active, reference=True)
        np.testing.assert_array_equal(compiled[0], reference[0])
        np.testing.assert_array_equal(compiled[1], reference[1])
        touching += int(compiled[0].sum())
    assert touching > 300  # the test saw plenty of contacts, not only clear roads


def test_the_compiled_world_step_flags_what_the_numpy_contact_test_finds():
    import marl_highway
    from marl_highway.world import World, contacts, evolve, step_world

    env = marl_highway.parallel_env(num_cars=30, num_lanes=4)
    env.reset(seed=0)
    rng = np.random.default_rng(8)
    crashed = 0
    for trial in range(100):
        state = env.world.state.copy()
        state[:, 0] = rng.uniform(0.0, 60.0 + trial, env.world.num_vehicles)
        state[:, 1] = rng.uniform(0.0, env.world.road.width, env.world.num_vehicles)
        state[1:, 4] = state[1:, 3]
        alive = rng.random(env.world.num_vehicles) < 0.9
        world: World = evolve(env.world, state=state, alive=alive)
        actions = rng.normal(0.0, [0.05, 2.0], (world.num_vehicles, 2))
        stepped = step_world(world, actions, 0.2)
        collided, off_road = contacts(world, stepped.state, alive, reference=True)
        np.testing.assert_array_equal(stepped.collided, collided)
        np.testing.assert_array_equal(stepped.off_road, off_road)
        np.testing.assert_array_equal(stepped.alive, alive & ~collided & ~off_road)
        np.testing.assert_array_equal(stepped.state[~alive], state[~alive])  # the dead stay
        assert not step_world(world, actions, 0.2, detect=False).collided.any()
        crashed += int(collided.sum() + off_road.sum())
    assert crashed > 100  # plenty of contacts, not only clear roads
