"""Reading one levelX recording (highD or exiD) into the world's frame.

A recording is three CSV files that share a prefix ``DIR/XX``: ``XX_recordingMeta.csv``
(one row), ``XX_tracksMeta.csv`` (one row per vehicle) and ``XX_tracks.csv`` (one row per
vehicle and frame); exiD's tracks are told apart by their columns (``trackId``,
``xCenter``). The traps of the highD format, each handled here:

- ``x``, ``y`` are the **upper-left corner** of the vehicle's box, in an image frame whose
  ``+y`` points **down**; ``width`` is the box's extent along ``x`` (the vehicle's
  **length**), ``height`` its extent along ``y`` (its **width**);
- ``drivingDirection`` 1 is the upper lanes, travelling towards ``-x``; 2 the lower lanes,
  towards ``+x``; ``upperLaneMarkings`` / ``lowerLaneMarkings`` are the ``;``-separated
  image ``y`` of each side's markings;
- there is no heading column (it is taken from the velocities); frames count from 1 (the
  reader takes frames as they come: time is ``(frame - first frame) / frameRate``).

exiD's: ``xCenter`` / ``yCenter`` are box centres in the local frame of a curved site
(``+y`` up), whose lanes, and where along the road they are, only the site's Lanelet2 map
tells (``marl_highway.recordings.lanelet2``: the carriageway's left edge is the road's
``x``, its widest cross-section its lanes); ``heading`` is in degrees; ``width`` and
``length`` are as named; ``laneletId`` may be a ``;``-separated list; frames count from 0.
A vehicle is on the road where its box is (``EDGE_MARGIN``): a ramp's vehicles join and
leave it; the other carriageway is not read.

Normalised to the world's frame (``marl_highway.world``): one direction of travel kept,
``+x`` along it, ``y`` up from the right edge of the rightmost lane (lane 0), every
position a box centre, speeds along the heading. A missing or malformed column stops the
read with a ``RecordingError`` that names the file, the column and the row.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from marl_highway.recordings.errors import RecordingError
from marl_highway.recordings.lanelet2 import read_lanelet_map, road_frame

RECORDING_META = ("id", "frameRate", "upperLaneMarkings", "lowerLaneMarkings")
"""Columns of ``XX_recordingMeta.csv`` the reader needs."""
TRACKS_META = ("id", "width", "height", "class", "drivingDirection")
"""Columns of ``XX_tracksMeta.csv`` the reader needs (``width`` is the length)."""
TRACKS = ("frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity")
"""Columns of ``XX_tracks.csv`` the reader needs."""
DIRECTIONS = (1, 2)
"""highD's ``drivingDirection``: 1 the upper lanes (towards ``-x``), 2 the lower (``+x``)."""
TRUCK_CLASSES = ("truck", "bus", "truck_bus")
"""Classes of a truck, compared in lower case (highD's ``Truck`` / ``Bus``, exiD's ``truck``,
the ``truck_bus`` of levelX's other datasets; exiD's ``van`` is a car)."""
EXID_RECORDING_META = ("recordingId", "locationId", "frameRate", "xUtmOrigin", "yUtmOrigin")
"""Columns of an exiD ``XX_recordingMeta.csv`` the reader needs."""
EXID_TRACKS_META = ("trackId", "width", "length", "class")
"""Columns of an exiD ``XX_tracksMeta.csv`` the reader needs."""
EXID_TRACKS = ("trackId", "frame", "xCenter", "yCenter", "heading", "xVelocity", "yVelocity",
               "laneletId")  # fmt: skip
"""Columns of an exiD ``XX_tracks.csv`` the reader needs."""
MAP_FOLDERS = ("../maps/lanelet2", "maps/lanelet2", ".")
"""Folders, relative to an exiD recording's, searched for its site's map
``location<locationId>.osm`` (the dataset's own layout first)."""
EDGE_MARGIN = 0.25
"""m: an exiD vehicle is on the straight road where its box keeps this inside the outer
markings (so that the env's truck, a little longer or wider than a recorded one, is on the
road wherever the recorded one was: the world's off-road rule has no margin)."""
MIN_STRETCH = 0.5
"""The least ratio of a point's own arc to the reference's taken (a point as far inside a
curve as half its radius; beyond that the straightened frame means nothing)."""
MOVING_SPEED = 1.0
"""m/s: at this speed or more an exiD vehicle's heading is its velocity's direction, below
it the ``heading`` column's (the velocity's direction is noise when nearly standing)."""


@dataclass(frozen=True, eq=False)
class Recording:
    """One direction of travel of a recording, in the world's frame. Arrays are float64
    unless said otherwise.

    Attributes:
        name: the recording's prefix name (``"01"`` of ``DIR/01``).
        dataset: ``"highD"`` or ``"exiD"``.
        frame_rate: Hz of the samples (the file's, or the rate resampled to).
        direction: highD: the ``drivingDirection`` kept; exiD: the carriageway's first
            lanelet (of ``RoadFrame.lanelets``: the same for every vehicle on it).
        lane_markings: ``(L + 1,)`` m, ascending from 0: lane ``i`` lies between markings
            ``i`` and ``i + 1`` (lane 0 the rightmost).
        track_ids: ``(V,)`` int64 the file's vehicle ids.
        is_truck: ``(V,)`` bool (class Truck or Bus).
        length, width: ``(V,)`` m.
        time: ``(F,)`` s from the recording's first frame.
        states: ``(F, V, 4)`` ``[p_x, p_y, v, theta]`` (m, m, m/s, rad): the box centre, the
            speed and the heading (from the velocities); NaN where absent.
        present: ``(F, V)`` bool, the vehicle is in the recording at that time.
    """

    name: str
    dataset: str
    frame_rate: float
    direction: int
    lane_markings: np.ndarray
    track_ids: np.ndarray
    is_truck: np.ndarray
    length: np.ndarray
    width: np.ndarray
    time: np.ndarray
    states: np.ndarray
    present: np.ndarray

    @property
    def num_lanes(self) -> int:
        return len(self.lane_markings) - 1

    def lane_of(self, p_y: np.ndarray) -> np.ndarray:
        """int64 lane of each lateral position ``p_y`` m (clipped to the lanes)."""
        lane = np.searchsorted(self.lane_markings, np.asarray(p_y, dtype=np.float64)) - 1
        return np.clip(lane, 0, self.num_lanes - 1).astype(np.int64)

    def part(self, first: int, last: int, vehicles: np.ndarray) -> Recording:
        """Samples ``first`` to ``last`` (inclusive) of the vehicle columns ``vehicles``
        (int64, in the order given)."""
        samples = slice(first, last + 1)
        return Recording(
            self.name, self.dataset, self.frame_rate, self.direction, self.lane_markings,
            self.track_ids[vehicles], self.is_truck[vehicles], self.length[vehicles],
            self.width[vehicles], self.time[samples], self.states[samples][:, vehicles],
            self.present[samples][:, vehicles],
        )  # fmt: skip

    def resampled(self, dt: float) -> Recording:
        """The recording at every ``dt`` s from its first sample: positions and velocity
        components interpolated linearly between the samples around each time (a vehicle is
        present where both are, or where the time is a sample's), speed and heading from the
        interpolated velocity; the recording itself where it is at ``1 / dt`` Hz already.
        Raises ``ValueError`` unless ``dt > 0``."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r} is not allowed; expected a number > 0 (s)")
        if abs(self.frame_rate * dt - 1.0) < 1e-12:
            return self
        times = self.time[0] + np.arange(0.0, self.time[-1] - self.time[0] + 1e-9, dt)
        last = len(self.time) - 1
        before = np.clip(np.searchsorted(self.time, times + 1e-9, side="right") - 1, 0, last)
        after = np.minimum(before + 1, last)
        span = self.time[after] - self.time[before]
        weight = np.where(span > 0.0, (times - self.time[before]) / np.where(span > 0, span, 1), 0)
        on_sample = weight < 1e-9
        present = self.present[before] & (self.present[after] | on_sample[:, None])
        low, high = planar(self.states[before]), planar(self.states[after])
        mixed = np.where(on_sample[:, None, None], low, low + weight[:, None, None] * (high - low))
        states = np.stack(
            [
                mixed[..., 0],
                mixed[..., 1],
                np.hypot(mixed[..., 2], mixed[..., 3]),
                np.arctan2(mixed[..., 3], mixed[..., 2]),
            ],
            axis=-1,
        )
        states[~present] = np.nan
        return Recording(
            self.name, self.dataset, 1.0 / dt, self.direction, self.lane_markings,
            self.track_ids, self.is_truck, self.length, self.width, times, states, present,
        )  # fmt: skip


def planar(states: np.ndarray) -> np.ndarray:
    """``[p_x, p_y, v_x, v_y]`` of ``[p_x, p_y, v, theta]`` states (same leading shape)."""
    speed, heading = states[..., 2], states[..., 3]
    return np.stack(
        [states[..., 0], states[..., 1], speed * np.cos(heading), speed * np.sin(heading)], -1
    )


class _Table(NamedTuple):
    """The data rows of one CSV file (``path``): ``rows`` of cells, ``columns`` each name's
    index."""

    path: Path
    columns: dict[str, int]
    rows: list[list[str]]

    def texts(self, column: str) -> list[str]:
        """The cells of ``column``, one per row (blank where a row is short)."""
        index = self.columns[column]
        return [row[index] if index < len(row) else "" for row in self.rows]


def _table(path: Path, columns: tuple[str, ...]) -> _Table:
    """The data rows of CSV ``path``, after checking that it has ``columns``."""
    if not path.is_file():
        raise RecordingError(path, None, None, "no such file")
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = [name.strip() for name in next(reader, [])]
        missing = [c for c in columns if c not in header]
        if missing:
            raise RecordingError(path, missing[0], None, f"missing; the file has {header}")
        rows = [row for row in reader if row]
    if not rows:
        raise RecordingError(path, None, None, "no data rows")
    return _Table(path, {name: index for index, name in enumerate(header)}, rows)


def _number(table: _Table, column: str, kind=float) -> np.ndarray:
    """Column ``column`` of ``table`` as float64 (or int64 with ``kind=int``), every entry
    checked: a blank or non-numeric value is a ``RecordingError`` naming its row."""
    texts = table.texts(column)
    try:  # numpy parses the whole column at once; a bad entry is then looked for row by row
        values = np.array(texts, dtype=np.float64)
    except ValueError:
        values = None
    if values is not None and np.all(np.isfinite(values)):
        if kind is not int:
            return values
        if np.all(values == np.round(values)):
            return values.astype(np.int64)
    for index, text in enumerate(texts, start=1):
        text = text.strip()
        try:
            value = float(text)
        except ValueError:
            raise RecordingError(table.path, column, index, f"{text!r} is not a number") from None
        if not math.isfinite(value) or (kind is int and value != int(value)):
            expected = "an integer" if kind is int else "a finite number"
            raise RecordingError(table.path, column, index, f"{text!r} is not {expected}")
    raise AssertionError("unreachable: numpy refused a column that every row's float took")


def _markings(path: Path, text: str, column: str) -> np.ndarray:
    """``;``-separated numbers of the meta file's ``column``, ascending."""
    try:
        values = np.sort([float(v) for v in text.split(";") if v.strip()])
    except ValueError:
        raise RecordingError(path, column, 1, f"{text!r} is not ';'-separated numbers") from None
    if len(values) < 2:
        raise RecordingError(path, column, 1, f"{text!r}: expected two markings or more")
    return values


class _Vehicles(NamedTuple):
    """Vehicles of a tracks meta file: ``(V,)`` ids, truck flags, lengths and widths (m)."""

    ids: np.ndarray
    is_truck: np.ndarray
    length: np.ndarray
    width: np.ndarray

    def kept(self, keep: np.ndarray) -> _Vehicles:
        return _Vehicles(*(column[keep] for column in self))


class _Rows(NamedTuple):
    """A recording's rows in the world's frame before they are put in arrays: ``frame``,
    ``track`` ``(N,)`` int64, ``states`` ``(N, 4)`` and ``kept`` ``(N,)`` bool, the rows
    of the direction or carriageway read (the vehicles those rows are of, among
    ``vehicles``, are the recording's)."""

    dataset: str
    frame_rate: float
    direction: int
    lane_markings: np.ndarray
    vehicles: _Vehicles
    frame: np.ndarray
    track: np.ndarray
    states: np.ndarray
    kept: np.ndarray
    tracks_path: Path


def _frame_rate(meta: _Table) -> float:
    frame_rate = float(_number(meta, "frameRate")[0])
    if frame_rate <= 0:
        raise RecordingError(meta.path, "frameRate", 1, f"{frame_rate!r}: expected > 0 (Hz)")
    return frame_rate


def _is_truck(vehicles: _Table) -> np.ndarray:
    return np.isin([text.strip().lower() for text in vehicles.texts("class")], TRUCK_CLASSES)


def _listed(tracks_path: Path, track: np.ndarray, ids: np.ndarray, column: str) -> None:
    """Stop at the first row of ``tracks_path`` whose vehicle the meta file does not list."""
    unknown = np.flatnonzero(~np.isin(track, ids))
    if unknown.size:
        meta = tracks_path.name.replace("_tracks.csv", "_tracksMeta.csv")
        problem = f"vehicle {int(track[unknown[0]])} is not in {meta}"
        raise RecordingError(tracks_path, column, int(unknown[0]) + 1, problem)


def _first_of(ids: np.ndarray, is_truck: np.ndarray, vehicle: int | None) -> int:
    """The row of the meta file of ``vehicle`` where it lists it, else of its first truck,
    else its first row."""
    if vehicle is not None and vehicle in ids:
        return int(np.flatnonzero(ids == vehicle)[0])
    return int(np.flatnonzero(is_truck)[0]) if is_truck.any() else 0


def _highd_world_frame(
    rows: _Table, direction: int, markings: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 4)`` ``[p_x, p_y, v, theta]`` of every row of ``XX_tracks.csv`` in the world's
    frame for ``direction`` (box centres, ``y`` from the right edge of travel), and the
    lane markings ``(L + 1,)`` ascending from 0, from the image ``markings`` of its side."""
    corner_x, corner_y = _number(rows, "x"), _number(rows, "y")
    centre_x = corner_x + 0.5 * _number(rows, "width")
    centre_y = corner_y + 0.5 * _number(rows, "height")
    velocity_x, velocity_y = _number(rows, "xVelocity"), _number(rows, "yVelocity")
    if direction == 2:  # towards +x; image y grows down, to the right of travel
        x, y, v_x, v_y = centre_x, markings[-1] - centre_y, velocity_x, -velocity_y
        lane_markings = markings[-1] - markings[::-1]
    else:  # towards -x; image y grows to the left of travel
        x, y, v_x, v_y = -centre_x, centre_y - markings[0], -velocity_x, velocity_y
        lane_markings = markings - markings[0]
    states = np.stack([x, y, np.hypot(v_x, v_y), np.arctan2(v_y, v_x)], axis=-1)
    return states, lane_markings


def _read_highd(folder: Path, name: str, direction: int | None, vehicle: int | None) -> _Rows:
    meta_path = folder / f"{name}_recordingMeta.csv"
    meta = _table(meta_path, RECORDING_META)
    frame_rate = _frame_rate(meta)
    vehicles_path = folder / f"{name}_tracksMeta.csv"
    vehicle_rows = _table(vehicles_path, TRACKS_META)
    ids = _number(vehicle_rows, "id", int)
    directions = _number(vehicle_rows, "drivingDirection", int)
    for index, value in enumerate(directions, start=1):
        if value not in DIRECTIONS:
            problem = f"{value} is not a driving direction; expected 1 (upper lanes) or 2"
            raise RecordingError(vehicles_path, "drivingDirection", index, problem)
    trucks = _is_truck(vehicle_rows)
    if direction is None:
        chosen = vehicle is not None and vehicle in ids
        direction = (
            int(directions[_first_of(ids, trucks, vehicle)]) if chosen or trucks.any() else 2
        )
    if direction not in set(directions.tolist()):
        present = sorted(set(directions.tolist()))
        problem = f"direction {direction!r} has no vehicle; the recording has {present}"
        raise RecordingError(vehicles_path, "drivingDirection", None, problem)
    side = "upperLaneMarkings" if direction == 1 else "lowerLaneMarkings"
    markings = _markings(meta_path, meta.texts(side)[0], side)
    # highD: the box's width is the vehicle's length, its height the vehicle's width
    vehicles = _Vehicles(ids, trucks, _number(vehicle_rows, "width"),
                         _number(vehicle_rows, "height"))  # fmt: skip
    tracks_path = folder / f"{name}_tracks.csv"
    rows = _table(tracks_path, TRACKS)
    frame = _number(rows, "frame", int)
    track = _number(rows, "id", int)
    _listed(tracks_path, track, ids, "id")
    states, lane_markings = _highd_world_frame(rows, direction, markings)
    kept = np.isin(track, ids[directions == direction])
    return _Rows("highD", frame_rate, direction, lane_markings, vehicles, frame, track, states,
                 kept, tracks_path)  # fmt: skip


def _first_lanelet(rows: _Table, own: np.ndarray) -> tuple[int, int]:
    """``(row, lanelet)``: the first of the rows ``own`` (0-based, in order of time) whose
    ``laneletId`` is not blank (a vehicle beside every lane has none), and its first lanelet
    (a ``;``-separated list where a vehicle is on two; every entry checked)."""
    index = rows.columns["laneletId"]
    for row in own.tolist():
        cells = rows.rows[row]
        text = cells[index].strip() if index < len(cells) else ""
        if not text:
            continue
        try:
            lanelets = [int(part) for part in text.split(";")]
        except ValueError:
            problem = f"{text!r} is not a lanelet id (an integer or ';'-separated integers)"
            raise RecordingError(rows.path, "laneletId", row + 1, problem) from None
        return row, lanelets[0]
    vehicle = rows.rows[int(own[0])][rows.columns["trackId"]]
    problem = f"vehicle {vehicle} is on no lanelet in any of its rows"
    raise RecordingError(rows.path, "laneletId", None, problem)


def _map_path(folder: Path, location: int, meta_path: Path) -> Path:
    name = f"location{location}.osm"
    candidates = [Path(os.path.normpath(folder / place / name)) for place in MAP_FOLDERS]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    problem = (
        f"locationId {location}: no Lanelet2 map at {', '.join(map(str, candidates))}; "
        "give its path (lanelet_map=, --map)"
    )
    raise RecordingError(meta_path, "locationId", 1, problem)


def _exid_vehicles(path: Path) -> _Vehicles:
    """The vehicles of an exiD ``XX_tracksMeta.csv``, sorted by id (so that a row's vehicle
    is found by bisection)."""
    table = _table(path, EXID_TRACKS_META)
    ids = _number(table, "trackId", int)
    vehicles = _Vehicles(ids, _is_truck(table), _number(table, "length"),
                         _number(table, "width"))  # fmt: skip
    return vehicles.kept(np.argsort(ids))


def _on_road(
    states: np.ndarray, vehicles: _Vehicles, track: np.ndarray, markings: np.ndarray
) -> np.ndarray:
    """``(N,)`` bool: the rows ``states`` ``(N, 4)`` (world frame) of vehicles ``track``
    ``(N,)`` whose whole box keeps ``EDGE_MARGIN`` inside the outer ``markings`` and that
    drive along the road: a ramp's vehicles are on it from where they have merged in to where
    they start to leave it, and never off its edges."""
    slot = np.searchsorted(vehicles.ids, track)
    lateral, heading = states[:, 1], states[:, 3]
    half_extent = 0.5 * (
        vehicles.length[slot] * np.abs(np.sin(heading))
        + vehicles.width[slot] * np.abs(np.cos(heading))
    )
    return (
        (lateral - half_extent >= EDGE_MARGIN)
        & (lateral + half_extent <= markings[-1] - EDGE_MARGIN)
        & (np.abs(heading) < 0.5 * math.pi)
    )


def _read_exid(folder: Path, name: str, vehicle: int | None, lanelet_map: Path | None) -> _Rows:
    meta_path = folder / f"{name}_recordingMeta.csv"
    meta = _table(meta_path, EXID_RECORDING_META)
    frame_rate = _frame_rate(meta)
    origin = (float(_number(meta, "xUtmOrigin")[0]),
              float(_number(meta, "yUtmOrigin")[0]))  # fmt: skip
    vehicles = _exid_vehicles(folder / f"{name}_tracksMeta.csv")
    ids = vehicles.ids
    tracks_path = folder / f"{name}_tracks.csv"
    rows = _table(tracks_path, EXID_TRACKS)
    frame = _number(rows, "frame", int)
    track = _number(rows, "trackId", int)
    _listed(tracks_path, track, ids, "trackId")
    chosen = int(ids[_first_of(ids, vehicles.is_truck, vehicle)])
    own = np.flatnonzero(track == chosen)
    if not own.size:
        raise RecordingError(tracks_path, "trackId", None, f"vehicle {chosen} has no rows")
    first_row, lanelet = _first_lanelet(rows, own[np.argsort(frame[own], kind="stable")])
    if lanelet_map is None:
        location = int(_number(meta, "locationId", int)[0])
        lanelet_map = _map_path(folder, location, meta_path)
    lanelets = read_lanelet_map(lanelet_map, origin)
    if lanelet not in lanelets.lanelets:
        problem = f"lanelet {lanelet} of vehicle {chosen} is not in the map {lanelet_map}"
        raise RecordingError(tracks_path, "laneletId", first_row + 1, problem)
    centre = np.stack([_number(rows, "xCenter"),
                       _number(rows, "yCenter")], axis=-1)  # fmt: skip
    velocity_x = _number(rows, "xVelocity")
    velocity_y = _number(rows, "yVelocity")
    speed = np.hypot(velocity_x, velocity_y)
    heading = np.where(speed >= MOVING_SPEED, np.arctan2(velocity_y, velocity_x),
                       np.radians(_number(rows, "heading")))  # fmt: skip
    # the carriageway the chosen vehicle drives along most (from an on-ramp: the one it joins)
    frame_of_road = road_frame(lanelets, lanelet, centre[own], heading[own])
    markings = frame_of_road.lane_markings
    on_road = frame_of_road.project(centre)
    relative = heading - on_road.heading
    # the straight road's velocity: along it, a point r m right of a curve of curvature k
    # covers (1 + k r) m of its own for each m of the reference's arc
    stretch = np.maximum(1.0 + on_road.curvature * on_road.r, MIN_STRETCH)
    along_x, across_y = np.cos(relative) / stretch, np.sin(relative)
    heading = np.arctan2(across_y, along_x)
    speed = speed * np.hypot(along_x, across_y)
    states = np.stack([on_road.s, markings[-1] - on_road.r, speed, heading], axis=-1)
    kept = _on_road(states, vehicles, track, markings)
    if not kept[own].any():
        problem = (
            f"vehicle {chosen} is never on the road of its lanelet {lanelet}'s carriageway "
            f"(the left edge of lanelets {list(frame_of_road.lanelets)} of {lanelet_map}) "
            "in its direction of travel: do the map's lanelets point against the traffic?"
        )
        raise RecordingError(tracks_path, "laneletId", first_row + 1, problem)
    carriageway = frame_of_road.lanelets[0]
    return _Rows("exiD", frame_rate, carriageway, markings, vehicles, frame, track, states, kept,
                 tracks_path)  # fmt: skip


def _header(path: Path) -> list[str]:
    """The column names of CSV ``path`` (none where it is missing or empty)."""
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        return [name.strip() for name in next(csv.reader(handle), [])]


def read_recording(
    prefix: str | Path,
    direction: int | None = None,
    window: tuple[float, float] | None = None,
    *,
    vehicle: int | None = None,
    lanelet_map: str | Path | None = None,
) -> Recording:
    """The levelX recording ``prefix`` (``DIR/XX``: the files ``DIR/XX_recordingMeta.csv``,
    ``DIR/XX_tracksMeta.csv`` and ``DIR/XX_tracks.csv``; highD or exiD, told apart by the
    tracks' columns) in the world's frame, at the file's frame rate
    (``Recording.resampled`` gives the env's ``dt``).

    highD: the vehicles of ``direction`` (``DIRECTIONS``; None: that of ``vehicle``, a track
    id, else of the first truck, else 2). exiD: the vehicles on the carriageway of
    ``vehicle`` (default the first truck, else the first vehicle), on the road of the
    site's Lanelet2 map (``lanelet_map``; default ``location<locationId>.osm`` in
    ``MAP_FOLDERS`` of ``DIR``), each where it is on that road (module docstring).

    With ``window`` ``(start, end)`` in s from the first frame, only those frames and the
    vehicles present in them (a whole recording is ``(frames, vehicles, 4)`` floats: about
    0.7 GB for a 20-minute highD one).

    Raises:
        RecordingError: a file is missing, or a column (naming the file, the column and the
            row), or ``direction`` is not one the recording has, or the map cannot be read.
        ValueError: ``window`` is not ``0 <= start < end``, or an argument is given that the
            recording's dataset has no use for (``direction`` for exiD, ``lanelet_map`` for
            highD).
        ImportError: an exiD recording without pyproj (the ``recordings`` extra).
    """
    prefix = Path(prefix)
    folder, name = prefix.parent, prefix.name
    if window is not None and not (0.0 <= window[0] < window[1]):
        raise ValueError(f"window = {window!r} is not allowed; expected 0 <= start < end (s)")
    header = _header(folder / f"{name}_tracks.csv")
    if "xCenter" in header or "trackId" in header:
        if direction is not None:
            raise ValueError(
                f"direction = {direction!r} is not allowed for the exiD recording {name!r}: "
                "its carriageway is that of vehicle= (default the first truck)"
            )
        rows = _read_exid(folder, name, vehicle, None if lanelet_map is None else Path(lanelet_map))
    else:
        if lanelet_map is not None:
            raise ValueError(
                f"lanelet_map = {str(lanelet_map)!r} is not allowed for the highD recording "
                f"{name!r}: its lanes are in its meta file"
            )
        rows = _read_highd(folder, name, direction, vehicle)
    return _assembled(rows, name, window)


def _assembled(rows: _Rows, name: str, window: tuple[float, float] | None) -> Recording:
    """``rows`` put in arrays: the frames of ``window`` (s from the file's first frame), the
    vehicles with a kept row in them."""
    frame, track = rows.frame, rows.track
    first = int(frame.min())
    mine = rows.kept.copy()
    if window is not None:
        start, end = window
        mine &= (frame >= first + start * rows.frame_rate) & (
            frame <= first + end * rows.frame_rate
        )
    if not mine.any():
        raise RecordingError(rows.tracks_path, "frame", None, f"no frame in the window {window!r}")
    vehicles = rows.vehicles.kept(np.isin(rows.vehicles.ids, track[mine]))
    frames = np.arange(int(frame[mine].min()), int(frame[mine].max()) + 1)
    states = np.full((len(frames), len(vehicles.ids), 4), np.nan)
    present = np.zeros((len(frames), len(vehicles.ids)), dtype=bool)
    at = frame[mine] - frames[0]
    order = np.argsort(vehicles.ids)
    slots = order[np.searchsorted(vehicles.ids, track[mine], sorter=order)]
    states[at, slots] = rows.states[mine]
    present[at, slots] = True
    return Recording(
        name=name,
        dataset=rows.dataset,
        frame_rate=rows.frame_rate,
        direction=rows.direction,
        lane_markings=rows.lane_markings,
        track_ids=vehicles.ids,
        is_truck=vehicles.is_truck,
        length=vehicles.length,
        width=vehicles.width,
        time=(frames - first) / rows.frame_rate,  # from the recording's first frame
        states=states,
        present=present,
    )
