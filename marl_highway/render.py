"""Top-down rendering of a ``World`` with Pillow's ``ImageDraw``, and GIF writing.

A frame is the road around the truck (lane markings, the exit, distance posts every 50 m,
the vehicles as their footprints, optional overlays such as plans and predictions) above a
panel with the time, the truck's speed and lane, the distance to the exit and a legend of
the cars' cooperativeness colours (and of the overlays drawn).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from marl_highway.drivers import DRIVER
from marl_highway.geometry import part_rectangles, rectangle_corners
from marl_highway.world import TRUCK, World

ASPHALT = (70, 70, 76)
VERGE = (96, 140, 84)
MARKING = (235, 235, 235)
EXIT = (230, 190, 40)
TRACTOR = (30, 90, 200)
TRAILER = (110, 150, 230)
PANEL = (28, 28, 32)
TEXT = (250, 250, 250)
POST = (200, 200, 190)
UNCOOPERATIVE = np.array([215, 50, 45])
COOPERATIVE = np.array([50, 175, 75])
PANEL_HEIGHT = 34
"""Pixel rows of the label and legend panel under the road."""
POST_SPACING = 50.0
"""m between the distance posts on the verge."""


class Overlay(NamedTuple):
    """A polyline drawn over the road: ``points (K, 2)`` in m (world ``x``, ``y``), an RGB
    ``colour``, a ``width`` in pixels and a ``label`` for the legend (None: not listed)."""

    points: np.ndarray
    colour: tuple[int, int, int]
    width: int = 2
    label: str | None = None


def vehicle_colours(world: World) -> np.ndarray:
    """``(2V, 3)`` uint8 colour of each footprint rectangle (front, rear per vehicle).

    The truck is blue (tractor darker than trailer); cars blend from red (cooperativeness 0)
    to green (cooperativeness 1).
    """
    cooperativeness = np.clip(world.driver[:, DRIVER["cooperativeness"]], 0.0, 1.0)[:, None]
    cars = (1.0 - cooperativeness) * UNCOOPERATIVE + cooperativeness * COOPERATIVE
    colours = np.repeat(cars, 2, axis=0)
    colours[0 : 2 * world.num_trucks : 2] = TRACTOR
    colours[1 : 2 * world.num_trucks : 2] = TRAILER
    return colours.astype(np.uint8)


def followed_truck(world: World) -> int:
    """The slot the camera follows: the first truck still on the road (truck 0 if none)."""
    on_road = np.flatnonzero(world.alive[: world.num_trucks])
    return int(on_road[0]) if on_road.size else TRUCK


class _View:
    """World metres to pixel coordinates of the road part of a frame."""

    def __init__(self, world: World, scale: float, behind: float, ahead: float, verge: float):
        self.scale = scale
        self.x_start = float(world.state[followed_truck(world), 0]) - behind
        self.top_y = world.road.width + verge
        self.width = round((behind + ahead) * scale)
        self.height = round((world.road.width + 2 * verge) * scale)

    def column(self, x: np.ndarray | float) -> np.ndarray | float:
        return (np.asarray(x) - self.x_start) * self.scale

    def row(self, y: np.ndarray | float) -> np.ndarray | float:
        return (self.top_y - np.asarray(y)) * self.scale

    def line_row(self, y: float, thickness: int) -> int:
        """The first of ``thickness`` pixel rows of a line at ``y``, kept inside the frame:
        the row is floored, never rounded, so that no line can fall between two rows."""
        centre = int(np.clip(np.floor(self.row(y)), 0, self.height - 1))
        return int(np.clip(centre - thickness // 2, 0, self.height - thickness))

    def columns(self, x_start: float, x_end: float) -> tuple[int, int] | None:
        """The first and last pixel column of the road span ``[x_start, x_end]`` m, clipped
        to the frame; None if no column of it is in view. Columns are whole pixels so that a
        span starting in the frame's last fractional column still gives ``first <= last``."""
        left, right = np.clip([self.column(x_start), self.column(x_end)], -1, self.width + 1)
        first = max(int(np.floor(left)), 0)
        last = min(int(np.ceil(right)) - 1, self.width - 1)
        return (first, last) if first <= last else None

    def points(self, points: np.ndarray) -> list[tuple[float, float]]:
        points = np.asarray(points, dtype=np.float64)
        return list(zip(self.column(points[:, 0]), self.row(points[:, 1]), strict=True))


def _draw_road(draw: ImageDraw.ImageDraw, world: World, view: _View, verge: float) -> None:
    road = world.road
    draw.rectangle((0, 0, view.width, view.height), fill=VERGE)
    draw.rectangle(
        (0, round(view.row(road.width)), view.width - 1, round(view.row(0.0)) - 1), fill=ASPHALT
    )
    exit_strip = view.columns(road.exit_position, np.inf)
    if exit_strip is not None:  # the exit lane beyond lane 0, from the exit on
        draw.rectangle(
            (exit_strip[0], round(view.row(0.0)), exit_strip[1], view.height - 1), fill=EXIT
        )
        exit_column = round(view.column(road.exit_position))
        if exit_column >= 0:
            draw.rectangle((exit_column - 1, 0, exit_column + 1, view.height - 1), fill=EXIT)
    thickness = max(1, round(0.15 * view.scale))
    dash, period = 3.0, 12.0  # m: a 3 m dash every 12 m, fixed to the road
    first = np.floor(view.x_start / period) * period
    dash_starts = np.arange(first, view.x_start + view.width / view.scale + period, period)
    for lane in range(road.num_lanes + 1):
        top = view.line_row(lane * road.lane_width, thickness)
        bottom = top + thickness - 1
        if lane in (0, road.num_lanes):
            draw.rectangle((0, top, view.width - 1, bottom), fill=MARKING)
            continue
        for start in dash_starts:
            span = view.columns(start, start + dash)
            if span is not None:
                draw.rectangle((span[0], top, span[1], bottom), fill=MARKING)
    font = ImageFont.load_default()
    first_post = np.ceil(view.x_start / POST_SPACING) * POST_SPACING
    for post in np.arange(first_post, view.x_start + view.width / view.scale, POST_SPACING):
        column = view.column(post)
        draw.rectangle((column - 1, 1, column + 1, max(verge * view.scale * 0.6, 3)), fill=POST)
        draw.text((column + 4, 1), f"{post + 0.0:.0f} m", fill=POST, font=font)


def _draw_vehicles(draw: ImageDraw.ImageDraw, world: World, view: _View) -> None:
    centres, axes, half = part_rectangles(world.footprint())
    corners = rectangle_corners(centres, axes, half)
    colours = vehicle_colours(world)
    alive = np.repeat(world.alive, 2)
    right_edge = view.x_start + view.width / view.scale
    for rectangle in np.flatnonzero(alive):
        x = corners[rectangle, :, 0]
        if x.max() < view.x_start or x.min() > right_edge:
            continue
        colour = tuple(int(c) for c in colours[rectangle])
        draw.polygon(view.points(corners[rectangle]), fill=colour)


def _draw_panel(
    draw: ImageDraw.ImageDraw,
    world: World,
    view: _View,
    overlays: Sequence[Overlay],
) -> None:
    road, top = world.road, view.height
    font = ImageFont.load_default()
    draw.rectangle((0, top, view.width - 1, top + PANEL_HEIGHT - 1), fill=PANEL)
    followed = followed_truck(world)
    state = world.state[followed]
    lane = int(road.lane_of(state[1]))
    to_exit = road.exit_position - float(state[0])
    name = "truck" if world.num_trucks == 1 else f"truck {followed}"
    label = f"t = {world.time:4.1f} s   {name} {3.6 * state[2]:4.1f} km/h, lane {lane}   " + (
        f"exit in {to_exit:.0f} m" if to_exit > 0 else "past the exit"
    )
    others = [t for t in range(world.num_trucks) if t != followed and world.alive[t]]
    for truck in others:
        label += f"   truck {truck} lane {int(road.lane_of(world.state[truck, 1]))}"
    draw.text((4, top + 3), label, fill=TEXT, font=font)
    exit_column = view.column(road.exit_position)
    if exit_column >= view.width:  # out of view ahead: an arrow at the exit lane's edge
        y = (round(view.row(0.0)) + view.height) / 2
        tip = view.width - 2
        draw.polygon([(tip, y), (tip - 10, y - 5), (tip - 10, y + 5)], fill=EXIT)
    # legend: the cars' cooperativeness ramp, then the overlays
    x, y = 4, top + 19
    draw.text((x, y), "car cooperativeness 0", fill=TEXT, font=font)
    x += round(draw.textlength("car cooperativeness 0", font=font)) + 4
    for step in range(40):
        blend = step / 39
        colour = (1 - blend) * UNCOOPERATIVE + blend * COOPERATIVE
        draw.rectangle((x + step, y + 2, x + step, y + 9), fill=tuple(int(c) for c in colour))
    x += 44
    draw.text((x, y), "1", fill=TEXT, font=font)
    x += 16
    shown: set[str] = set()
    for overlay in overlays:
        if overlay.label is None or overlay.label in shown:
            continue
        shown.add(overlay.label)
        draw.line([(x, y + 6), (x + 14, y + 6)], fill=overlay.colour, width=overlay.width)
        draw.text((x + 18, y), overlay.label, fill=TEXT, font=font)
        x += 26 + round(draw.textlength(overlay.label, font=font))


def render_frame(
    world: World,
    pixels_per_metre: float = 8.0,
    behind: float = 45.0,
    ahead: float = 75.0,
    verge: float = 2.5,
    overlays: Sequence[Overlay] = (),
    panel: bool = True,
) -> np.ndarray:
    """A ``(H, W, 3)`` uint8 image of the road around the truck.

    The view spans ``behind`` m behind to ``ahead`` m ahead of the truck's joint and the road
    plus a ``verge`` m either side; up in the image is left on the road (larger ``y``).
    Lane markings are dashed, road edges solid, the exit is the yellow strip beyond lane 0
    from ``exit_position`` on (an arrow at the right edge while it is out of view). With
    ``panel``, ``PANEL_HEIGHT`` rows under the road hold the labels and the legend.
    ``overlays`` are drawn over the vehicles.
    """
    view = _View(world, pixels_per_metre, behind, ahead, verge)
    height = view.height + (PANEL_HEIGHT if panel else 0)
    image = Image.new("RGB", (view.width, height), VERGE)
    draw = ImageDraw.Draw(image)
    _draw_road(draw, world, view, verge)
    _draw_vehicles(draw, world, view)
    for overlay in overlays:
        points = np.asarray(overlay.points, dtype=np.float64)
        if points.ndim == 2 and len(points) >= 2 and np.all(np.isfinite(points)):
            draw.line(view.points(points), fill=overlay.colour, width=overlay.width)
    if panel:
        _draw_panel(draw, world, view, overlays)
    return np.asarray(image, dtype=np.uint8)


def save_gif(frames: Iterable[np.ndarray], path: str | Path, fps: float = 5.0) -> Path:
    """Write ``(H, W, 3)`` uint8 frames to an animated GIF at ``fps`` frames per second."""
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
