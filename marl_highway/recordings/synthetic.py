"""Small synthetic recordings in the levelX formats, written on demand (nothing licensed is
shipped): for the tests, which read them back, and for trying the recorded-traffic commands
without the datasets (``write_demo``).

highD (``write_highd``): both directions, the width / height swap, the box's upper-left
corner in an image frame with +y down, ';'-separated markings, 0 neighbours, frames from 0
or from 1. exiD (``write_exid``, with its site's Lanelet2 map in WGS84; pyproj, the
``recordings`` extra): a curved site with an exit or an entry, an opposite carriageway, a
walkway, a regulatory element, ';' lanelet lists, -1 and blank neighbours, frames from 0.
Vehicles drive at constant velocity (highD) or along the road's own coordinates (exiD); they
are not traffic, only the formats' geometry.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

UPPER = (2.0, 5.75, 9.5, 13.25)
"""Image y of the upper lanes' markings (direction 1, towards -x), m."""
LOWER = (17.0, 20.75, 24.5, 28.25)
"""Image y of the lower lanes' markings (direction 2, towards +x), m."""


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a synthetic recording: centre ``x0`` (image m) at its first frame,
    image ``y`` centre ``y0``, velocities in image axes (``vx`` < 0 in direction 1)."""

    id: int
    kind: str  # "Car" or "Truck"
    direction: int
    length: float
    width: float
    x0: float
    y0: float
    vx: float
    vy: float = 0.0
    first: int = 0  # frames after the recording's first
    frames: int = 50


def write_highd(folder: Path, name: str, vehicles: list[Vehicle], first_frame: int = 1,
                frame_rate: float = 25.0) -> Path:  # fmt: skip
    """Write ``folder/name_*.csv`` and return the prefix ``folder/name``."""
    folder.mkdir(parents=True, exist_ok=True)
    prefix = folder / name
    with open(f"{prefix}_recordingMeta.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "frameRate", "locationId", "speedLimit", "numCars", "numTrucks",
                         "upperLaneMarkings", "lowerLaneMarkings"])  # fmt: skip
        trucks = sum(v.kind == "Truck" for v in vehicles)
        writer.writerow([int(name), frame_rate, 1, -1, len(vehicles) - trucks, trucks,
                         ";".join(map(str, UPPER)), ";".join(map(str, LOWER))])  # fmt: skip
    with open(f"{prefix}_tracksMeta.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "width", "height", "initialFrame", "finalFrame", "numFrames",
                         "class", "drivingDirection"])  # fmt: skip
        for v in vehicles:
            start = first_frame + v.first
            writer.writerow([v.id, v.length, v.width, start, start + v.frames - 1, v.frames,
                             v.kind, v.direction])  # fmt: skip
    with open(f"{prefix}_tracks.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity",
                         "xAcceleration", "yAcceleration", "precedingId", "followingId",
                         "laneId"])  # fmt: skip
        for v in vehicles:
            for k in range(v.frames):
                t = k / frame_rate
                centre_x, centre_y = v.x0 + v.vx * t, v.y0 + v.vy * t
                writer.writerow([first_frame + v.first + k, v.id, centre_x - v.length / 2,
                                 centre_y - v.width / 2, v.length, v.width, v.vx, v.vy, 0.0,
                                 0.0, 0, 0, 2])  # fmt: skip
    return prefix


def corrupt(path: Path, column: str, change: str | None, row: int) -> None:
    """Rewrite CSV ``path`` with ``column`` dropped (``change`` None) or its cell of data row
    ``row`` (1-based) set to ``change``."""
    lines = path.read_text().splitlines()
    index = lines[0].split(",").index(column)
    if change is None:
        cells = [line.split(",") for line in lines]
        lines = [",".join(line[:index] + line[index + 1 :]) for line in cells]
    else:
        cells = lines[row].split(",")
        cells[index] = change
        lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


# exiD: a carriageway of two lanes on a left-hand curve, with an exit (a lane added on the
# right that becomes a ramp leaving it) or an entry (a ramp that joins it as a lane added on
# the right), and an opposite carriageway beyond a median; its Lanelet2 map in WGS84, placed
# by the recording's UTM origin (zone 32, where exiD's sites are).

EXID_ORIGIN = (294000.0, 5628000.0)
"""``xUtmOrigin``, ``yUtmOrigin`` of the synthetic exiD recordings, m (UTM zone 32)."""
EXID_LANE = 3.75
SECTIONS = (0.0, 120.0, 240.0, 360.0)
"""m along the left edge: two lanes (an entry's ramp beside them), then a third lane on the
right (an exit's or the entry's), then two lanes (an exit's ramp beside them)."""
RAMP_RADIUS = 200.0
"""m: a ramp lies ``d^2 / (2 RAMP_RADIUS)`` right of the added lane at ``d`` m from where
it leaves (the gore) or joins it."""
MEDIAN = 2.0


@dataclass(frozen=True)
class ExitRoad:
    """The road of a synthetic exiD recording: its left edge starts at ``start`` (local m)
    heading ``heading`` (rad) and turns at ``curvature`` (1/m, > 0 to the left)."""

    start: tuple[float, float] = (-150.0, 40.0)
    heading: float = -0.2
    curvature: float = 1.0 / 1000.0
    ramp: str = "exit"  # or "entry"

    def point(self, s, r):
        """Local ``(x, y)`` of the point ``r`` m right of the left edge at arc length ``s``
        (arrays broadcast), and the edge's heading there."""
        s, r = np.asarray(s, dtype=float), np.asarray(r, dtype=float)
        psi = self.heading + self.curvature * s
        if self.curvature == 0.0:
            x = self.start[0] + s * np.cos(self.heading)
            y = self.start[1] + s * np.sin(self.heading)
        else:
            x = self.start[0] + (np.sin(psi) - np.sin(self.heading)) / self.curvature
            y = self.start[1] - (np.cos(psi) - np.cos(self.heading)) / self.curvature
        return x + r * np.sin(psi), y - r * np.cos(psi), psi


def ramp_offset(s, ramp: str = "exit"):
    """m the ramp lies right of the added lane at ``s``, and its slope ``dr / ds``."""
    s = np.asarray(s, dtype=float)
    if ramp == "exit":
        beyond = np.maximum(s - SECTIONS[2], 0.0)
        return beyond**2 / (2.0 * RAMP_RADIUS), beyond / RAMP_RADIUS
    before = np.maximum(SECTIONS[1] - s, 0.0)
    return before**2 / (2.0 * RAMP_RADIUS), -before / RAMP_RADIUS


@dataclass(frozen=True)
class ExidVehicle:
    """A vehicle of a synthetic exiD recording, driven in the road's own coordinates: arc
    length ``s0 + speed * t`` along the left edge and ``r`` m to its right, moving from
    ``r0`` to ``r1`` over ``[t0, t1]`` s (a smoothstep); ``ramp``: it follows the road's
    ramp where it has one (an exit's past the gore, an entry's before it joins);
    ``opposite``: on the other carriageway, driving the other way."""

    id: int
    kind: str  # "car", "truck" or "van"
    length: float
    width: float
    s0: float
    r0: float
    speed: float
    r1: float | None = None
    t0: float = 0.0
    t1: float = 1.0
    ramp: bool = False
    opposite: bool = False
    first: int = 0
    frames: int = 100

    def at(self, t, road: ExitRoad):
        """Local centre ``(x, y)``, velocity ``(vx, vy)`` and the road coordinates
        ``(s, r)`` at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        sign = -1.0 if self.opposite else 1.0
        s, s_dot = self.s0 + sign * self.speed * t, sign * self.speed * np.ones_like(t)
        r, r_dot = np.full_like(t, self.r0), np.zeros_like(t)
        if self.r1 is not None:
            u = np.clip((t - self.t0) / (self.t1 - self.t0), 0.0, 1.0)
            inside = (u > 0.0) & (u < 1.0)
            r = self.r0 + (self.r1 - self.r0) * u * u * (3.0 - 2.0 * u)
            r_dot = np.where(inside, (self.r1 - self.r0) * 6.0 * u * (1.0 - u), 0.0)
            r_dot = r_dot / (self.t1 - self.t0)
        if self.ramp:
            offset, slope = ramp_offset(s, road.ramp)
            r, r_dot = r + offset, r_dot + slope * s_dot
        x, y, psi = road.point(s, r)
        tangent = np.stack([np.cos(psi), np.sin(psi)])
        normal = np.stack([np.sin(psi), -np.cos(psi)])  # to the right
        velocity = s_dot * (1.0 + road.curvature * r) * tangent + r_dot * normal
        return x, y, velocity[0], velocity[1], s, r


def _exid_lanelet(s, r, ramp: str):
    """The synthetic map's lanelet id under ``(s, r)`` (0 off its carriageway): section
    ``k`` lane ``i`` (from the left) is ``100 (k + 1) + i``, the ramp 400."""
    section = np.clip(np.searchsorted(SECTIONS, s, side="right") - 1, 0, 2)
    lane = np.floor(np.asarray(r) / EXID_LANE).astype(int)
    lanes = np.where(section == 1, 3, 2)
    ids = 100 * (section + 1) + lane
    on_ramp = (section == (2 if ramp == "exit" else 0)) & (lane >= 2)
    return np.where(on_ramp, 400, np.where((lane >= 0) & (lane < lanes), ids, 0))


def write_lanelet_map(path: Path, road: ExitRoad, origin=EXID_ORIGIN) -> Path:
    """Write the synthetic site's Lanelet2 map (OSM XML, WGS84 nodes) to ``path``. Raises
    ``ImportError`` naming the extra without pyproj."""
    try:
        from pyproj import Transformer
    except ImportError:
        raise ImportError(
            "a synthetic exiD site's map is written in WGS84 with pyproj, which is not "
            "installed: pip install 'marl-highway[recordings]'"
        ) from None

    to_wgs84 = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    nodes: dict[tuple[float, float], int] = {}  # (s, r) -> node id: joints share nodes
    ways: list[tuple[int, list[int]]] = []
    relations: list[tuple[int, int, int, str]] = []

    def way(s_values, r_values) -> int:
        refs = []
        for s, r in zip(s_values, r_values, strict=True):
            key = (round(float(s), 6), round(float(r), 6))
            refs.append(nodes.setdefault(key, len(nodes) + 1))
        ways.append((1000 + len(ways), refs))
        return ways[-1][0]

    for section in range(3):
        s = np.linspace(SECTIONS[section], SECTIONS[section + 1], 25)
        lanes = 3 if section == 1 else 2
        lines = [way(s, np.full_like(s, b * EXID_LANE)) for b in range(lanes + 1)]
        for lane in range(lanes):
            relations.append((100 * (section + 1) + lane, lines[lane], lines[lane + 1], "highway"))
        if section == (2 if road.ramp == "exit" else 0):  # continuing, or becoming, lane 2
            offset, _ = ramp_offset(s, road.ramp)
            left = way(s, 2 * EXID_LANE + offset)
            right = way(s, 3 * EXID_LANE + offset)
            relations.append((400, left, right, "highway"))
        # the opposite carriageway, along -s: its left edge is at the median
        back = s[::-1]
        edge = [way(back, np.full_like(back, -MEDIAN - b * EXID_LANE)) for b in range(3)]
        for lane in range(2):
            relations.append((500 + 10 * section + lane, edge[lane], edge[lane + 1], "highway"))
        if section == 0:  # a walkway in the median, beside the left edge: not a road
            relations.append((600, way(s, np.full_like(s, -0.5 * MEDIAN)), lines[0], "walkway"))
    keys = np.array(list(nodes))
    x, y, _ = road.point(keys[:, 0], keys[:, 1])
    lon, lat = to_wgs84.transform(x + origin[0], y + origin[1])
    lines = _osm_lines(list(zip(nodes.values(), lat.tolist(), lon.tolist(), strict=True)),
                       ways, relations)  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _osm_lines(nodes: list[tuple[int, float, float]], ways: list[tuple[int, list[int]]],
               relations: list[tuple[int, int, int, str]]) -> list[str]:  # fmt: skip
    """The OSM XML lines of ``nodes`` ``(id, lat, lon)``, ``ways`` ``(id, node ids)`` (way
    ids written less 999, so that they reuse node ids as exiD's maps' do) and lanelet
    ``relations`` ``(id, left way, right way, subtype)``, and a regulatory element."""
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", "<osm version='0.6' generator='test'>"]
    for identifier, latitude, longitude in nodes:
        lines.append(f"  <node id='{identifier}' lat='{latitude!r}' lon='{longitude!r}' />")
    for identifier, refs in ways:
        lines.append(f"  <way id='{identifier - 999}'>")
        lines += [f"    <nd ref='{ref}' />" for ref in refs]
        lines += ["    <tag k='type' v='line_thin' />", "  </way>"]
    for identifier, left, right, subtype in relations:
        lines += [f"  <relation id='{identifier}'>",
                  f"    <member type='way' ref='{left - 999}' role='left' />",
                  f"    <member type='way' ref='{right - 999}' role='right' />",
                  "    <tag k='type' v='lanelet' />", f"    <tag k='subtype' v='{subtype}' />",
                  "  </relation>"]  # fmt: skip
    lines += ["  <relation id='700'>",  # a speed limit: neither a lanelet nor read
              f"    <member type='way' ref='{ways[0][0] - 999}' role='refers' />",
              "    <tag k='type' v='regulatory_element' />",
              "    <tag k='subtype' v='speed_limit' />", "  </relation>", "</osm>"]  # fmt: skip
    return lines


EXID_TRACK_COLUMNS = (
    "recordingId", "trackId", "frame", "trackLifetime", "xCenter", "yCenter", "heading",
    "width", "length", "xVelocity", "yVelocity", "xAcceleration", "yAcceleration",
    "lonVelocity", "latVelocity", "lonAcceleration", "latAcceleration", "traveledDistance",
    "latLaneCenterOffset", "laneWidth", "laneletId", "laneChange", "lonLaneletPos",
    "laneletLength", "leadId", "rearId", "leftLeadId", "leftRearId", "leftAlongsideId",
    "rightLeadId", "rightRearId", "rightAlongsideId",
)  # fmt: skip


def write_exid(folder: Path, name: str, vehicles: list[ExidVehicle], road: ExitRoad = ExitRoad(),
               location: int = 3, frame_rate: float = 25.0,
               first_frame: int = 0) -> Path:  # fmt: skip
    """Write ``folder/name_*.csv`` in the exiD format, and the site's map to
    ``folder/../maps/lanelet2/location<location>.osm`` (the dataset's layout); return the
    prefix ``folder/name``."""
    folder.mkdir(parents=True, exist_ok=True)
    write_lanelet_map(folder.parent / "maps" / "lanelet2" / f"location{location}.osm", road)
    prefix = folder / name
    with open(f"{prefix}_recordingMeta.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["recordingId", "locationId", "frameRate", "speedLimit", "weekday",
                         "startTime", "duration", "numTracks", "numVehicles", "numVRUs",
                         "latLocation", "lonLocation", "xUtmOrigin", "yUtmOrigin",
                         "orthoPxToMeter"])  # fmt: skip
        writer.writerow([int(name), location, frame_rate, -1, "Tuesday", 8, 10.0,
                         len(vehicles), len(vehicles), 0, 50.77, 6.08, *EXID_ORIGIN,
                         0.0127])  # fmt: skip
    with open(f"{prefix}_tracksMeta.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["recordingId", "trackId", "initialFrame", "finalFrame", "numFrames",
                         "width", "length", "class"])  # fmt: skip
        for v in vehicles:
            start = first_frame + v.first
            writer.writerow([int(name), v.id, start, start + v.frames - 1, v.frames, v.width,
                             v.length, v.kind])  # fmt: skip
    with open(f"{prefix}_tracks.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(EXID_TRACK_COLUMNS)
        for v in vehicles:
            t = np.arange(v.frames) / frame_rate
            x, y, vx, vy, s, r = v.at(t, road)
            # on a boundary (within half its width) a vehicle is on two lanelets: ';' lists
            here = _exid_lanelet(s, r - 0.5 * v.width, road.ramp)
            there = _exid_lanelet(s, r + 0.5 * v.width, road.ramp)
            for k in range(v.frames):
                lanelet = str(here[k]) if here[k] == there[k] else f"{here[k]};{there[k]}"
                if v.opposite:
                    lanelet = "510"
                heading = math.degrees(math.atan2(vy[k], vx[k])) % 360.0
                lists = ";".join(["0.0"] * len(lanelet.split(";")))
                writer.writerow([int(name), v.id, first_frame + v.first + k, k, x[k], y[k],
                                 heading, v.width, v.length, vx[k], vy[k], 0.0, 0.0,
                                 math.hypot(vx[k], vy[k]), 0.0, 0.0, 0.0, v.speed * t[k],
                                 lists, ";".join([str(EXID_LANE)] * len(lanelet.split(";"))),
                                 lanelet, 0, lists, lists, -1, -1, -1, -1, "", -1, -1,
                                 ""])  # fmt: skip
    return prefix


def write_demo(
    folder: str | Path, datasets: tuple[str, ...] = ("highD", "exiD")
) -> dict[str, Path]:
    """Write a small recording of each of ``datasets`` (``"highD"``, ``"exiD"``) below
    ``folder`` and return their prefixes by dataset (for ``marl-highway replay
    --recording``): in each a truck changes into the right lane among cars (on exiD into the
    exit lane, then leaves by the ramp), 16-20 s at 25 Hz. exiD's needs pyproj (the
    ``recordings`` extra). Raises ``ValueError`` for another dataset."""
    for dataset in datasets:
        if dataset not in ("highD", "exiD"):
            raise ValueError(f"datasets: {dataset!r} is not allowed; expected 'highD' or 'exiD'")
    folder = Path(folder)
    lane = 3.75
    lower = LOWER[0]
    highd = [
        # image y grows to the right of travel: +0.2 m/s takes the truck into lane 0
        Vehicle(1, "Truck", 2, 16.5, 2.55, x0=120.0, y0=lower + 1.5 * lane, vx=23.0, vy=0.2,
                frames=500),
        Vehicle(2, "Car", 2, 4.6, 1.9, x0=60.0, y0=lower + 0.5 * lane, vx=25.0, frames=500),
        Vehicle(3, "Car", 2, 4.4, 1.8, x0=200.0, y0=lower + 0.5 * lane, vx=24.0, frames=500),
        Vehicle(4, "Car", 2, 4.5, 1.8, x0=90.0, y0=lower + 1.5 * lane, vx=23.5, frames=500),
        Vehicle(5, "Car", 2, 4.7, 1.9, x0=40.0, y0=lower + 2.5 * lane, vx=31.0, frames=500),
        Vehicle(6, "Car", 2, 4.3, 1.8, x0=170.0, y0=lower + 1.5 * lane, vx=23.0, frames=500),
    ]  # fmt: skip
    exid = [
        ExidVehicle(1, "truck", 16.0, 2.5, s0=20.0, r0=1.5 * EXID_LANE, speed=22.0,
                    r1=2.5 * EXID_LANE, t0=2.0, t1=6.0, ramp=True, frames=400),
        ExidVehicle(2, "car", 4.5, 1.8, s0=5.0, r0=2.5 * EXID_LANE, speed=24.0, frames=400),
        ExidVehicle(3, "car", 4.5, 1.8, s0=60.0, r0=1.5 * EXID_LANE, speed=22.0, frames=400),
        ExidVehicle(4, "car", 4.5, 1.8, s0=-10.0, r0=1.5 * EXID_LANE, speed=22.5, frames=400),
        ExidVehicle(5, "van", 5.0, 2.0, s0=30.0, r0=0.5 * EXID_LANE, speed=29.0, frames=400),
    ]  # fmt: skip
    writers = {
        "highD": lambda: write_highd(folder / "highD", "01", highd),
        "exiD": lambda: write_exid(folder / "exiD" / "data", "00", exid),
    }
    return {dataset: writers[dataset]() for dataset in datasets}
