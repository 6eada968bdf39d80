"""Top-down raster rendering of a ``World`` with plain numpy, and GIF writing with Pillow."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from marl_highway.drivers import DRIVER
from marl_highway.geometry import part_rectangles
from marl_highway.world import TRUCK, World

ASPHALT = (70, 70, 76)
VERGE = (96, 140, 84)
MARKING = (235, 235, 235)
EXIT = (230, 190, 40)
TRACTOR = (30, 90, 200)
TRAILER = (110, 150, 230)
UNCOOPERATIVE = np.array([215, 50, 45])
COOPERATIVE = np.array([50, 175, 75])


def vehicle_colours(world: World) -> np.ndarray:
    """``(2V, 3)`` uint8 colour of each footprint rectangle (front, rear per vehicle).

    The truck is blue (tractor darker than trailer); cars blend from red (cooperativeness 0)
    to green (cooperativeness 1).
    """
    cooperativeness = np.clip(world.driver[:, DRIVER["cooperativeness"]], 0.0, 1.0)[:, None]
    cars = (1.0 - cooperativeness) * UNCOOPERATIVE + cooperativeness * COOPERATIVE
    colours = np.repeat(cars, 2, axis=0)
    colours[2 * TRUCK] = TRACTOR
    colours[2 * TRUCK + 1] = TRAILER
    return colours.astype(np.uint8)


def render_frame(
    world: World,
    pixels_per_metre: float = 8.0,
    behind: float = 45.0,
    ahead: float = 75.0,
    verge: float = 2.5,
) -> np.ndarray:
    """A ``(H, W, 3)`` uint8 image of the road around the truck.

    The view spans ``behind`` m behind to ``ahead`` m ahead of the truck's joint and the road
    plus a ``verge`` m either side; up in the image is left on the road (larger ``y``).
    Lane markings are dashed, road edges solid, the exit is the yellow strip beyond lane 0
    from ``exit_position`` on.
    """
    road = world.road
    scale = pixels_per_metre
    x_start = world.state[TRUCK, 0] - behind
    width = round((behind + ahead) * scale)
    height = round((road.width + 2 * verge) * scale)
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = VERGE
    x_pixels = x_start + (np.arange(width) + 0.5) / scale
    y_pixels = road.width + verge - (np.arange(height) + 0.5) / scale

    def rows_between(y_low: float, y_high: float) -> slice:
        top = int(np.clip(round((road.width + verge - y_high) * scale), 0, height))
        bottom = int(np.clip(round((road.width + verge - y_low) * scale), 0, height))
        return slice(top, bottom)

    image[rows_between(0.0, road.width)] = ASPHALT
    past_exit = x_pixels >= road.exit_position
    image[rows_between(-verge, 0.0), past_exit] = EXIT
    marking = max(1, round(0.15 * scale))  # pixel rows of a marking, at least one
    dashes = (np.floor(x_pixels / 3.0) % 4) == 0
    for lane in range(road.num_lanes + 1):
        y = lane * road.lane_width
        # centred on the line's pixel row; a band from rounded edges can come out empty
        centre = int(np.clip(np.floor((road.width + verge - y) * scale), 0, height - 1))
        top = int(np.clip(centre - marking // 2, 0, height - marking))
        band = slice(top, top + marking)
        if lane in (0, road.num_lanes):
            image[band] = MARKING
        else:
            image[band, dashes] = MARKING
    exit_column = round((road.exit_position - x_start) * scale)
    if 0 <= exit_column < width:
        image[:, max(exit_column - 1, 0) : exit_column + 1] = EXIT

    centres, axes, half = part_rectangles(world.footprint())
    colours = vehicle_colours(world)
    alive = np.repeat(world.alive, 2)
    for rect in np.flatnonzero(alive):
        radius = float(np.hypot(*half[rect]))
        columns = np.flatnonzero(np.abs(x_pixels - centres[rect, 0]) <= radius)
        rows = np.flatnonzero(np.abs(y_pixels - centres[rect, 1]) <= radius)
        if columns.size == 0 or rows.size == 0:
            continue
        dx = x_pixels[columns][None, :] - centres[rect, 0]
        dy = y_pixels[rows][:, None] - centres[rect, 1]
        along = dx * axes[rect, 0, 0] + dy * axes[rect, 0, 1]
        across = dx * axes[rect, 1, 0] + dy * axes[rect, 1, 1]
        inside = (np.abs(along) <= half[rect, 0]) & (np.abs(across) <= half[rect, 1])
        block = image[rows[0] : rows[-1] + 1, columns[0] : columns[-1] + 1]
        block[inside] = colours[rect]
    return image


def save_gif(frames: Iterable[np.ndarray], path: str | Path, fps: float = 5.0) -> Path:
    """Write ``(H, W, 3)`` uint8 frames to an animated GIF at ``fps`` frames per second."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    if not images:
        raise ValueError("save_gif needs at least one frame, got none")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=max(round(1000.0 / fps), 20),
        loop=0,
    )
    return path
