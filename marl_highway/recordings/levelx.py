"""Reading one levelX recording (highD) into the world's frame.

A recording is three CSV files that share a prefix ``DIR/XX``: ``XX_recordingMeta.csv``
(one row), ``XX_tracksMeta.csv`` (one row per vehicle) and ``XX_tracks.csv`` (one row per
vehicle and frame). The traps of the highD format, each handled here:

- ``x``, ``y`` are the **upper-left corner** of the vehicle's box, in an image frame whose
  ``+y`` points **down**; ``width`` is the box's extent along ``x`` (the vehicle's
  **length**), ``height`` its extent along ``y`` (its **width**);
- ``drivingDirection`` 1 is the upper lanes, travelling towards ``-x``; 2 the lower lanes,
  towards ``+x``; ``upperLaneMarkings`` / ``lowerLaneMarkings`` are the ``;``-separated
  image ``y`` of each side's markings;
- there is no heading column (it is taken from the velocities); frames count from 1 (the
  reader takes frames as they come: time is ``(frame - first frame) / frameRate``).

Normalised to the world's frame (``marl_highway.world``): one direction of travel kept,
``+x`` along it, ``y`` up from the right edge of the rightmost lane (lane 0), every
position a box centre, speeds along the heading. A missing or malformed column stops the
read with a ``RecordingError`` that names the file, the column and the row.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

RECORDING_META = ("id", "frameRate", "upperLaneMarkings", "lowerLaneMarkings")
"""Columns of ``XX_recordingMeta.csv`` the reader needs."""
TRACKS_META = ("id", "width", "height", "class", "drivingDirection")
"""Columns of ``XX_tracksMeta.csv`` the reader needs (``width`` is the length)."""
TRACKS = ("frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity")
"""Columns of ``XX_tracks.csv`` the reader needs."""
DIRECTIONS = (1, 2)
"""highD's ``drivingDirection``: 1 the upper lanes (towards ``-x``), 2 the lower (``+x``)."""
TRUCK_CLASSES = ("Truck", "Bus")


class RecordingError(ValueError):
    """A recording that cannot be read: the ``path`` of the file, the ``column`` and the
    ``row`` (1-based data row, None for the whole file), in the message too."""

    def __init__(self, path: Path, column: str | None, row: int | None, problem: str) -> None:
        where = str(path)
        if column is not None:
            where += f", column {column!r}"
        if row is not None:
            where += f", row {row}"
        super().__init__(f"{where}: {problem}")
        self.path, self.column, self.row = path, column, row


@dataclass(frozen=True, eq=False)
class Recording:
    """One direction of travel of a recording, in the world's frame. Arrays are float64
    unless said otherwise.

    Attributes:
        name: the recording's prefix name (``"01"`` of ``DIR/01``).
        dataset: ``"highD"``.
        frame_rate: Hz of the samples (the file's, or the rate resampled to).
        direction: the ``drivingDirection`` kept.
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

    def resampled(self, dt: float) -> Recording:
        """The recording at every ``dt`` s from its first sample: positions and velocity
        components interpolated linearly between the samples around each time (a vehicle is
        present where both are, or where the time is a sample's), speed and heading from the
        interpolated velocity. Raises ``ValueError`` unless ``dt > 0``."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r} is not allowed; expected a number > 0 (s)")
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


def _rows(path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    """The data rows of CSV ``path`` as dicts, after checking that it has ``columns``."""
    if not path.is_file():
        raise RecordingError(path, None, None, "no such file")
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        header = [name.strip() for name in reader.fieldnames or []]
        missing = [c for c in columns if c not in header]
        if missing:
            raise RecordingError(path, missing[0], None, f"missing; the file has {header}")
        reader.fieldnames = header
        rows = list(reader)
    if not rows:
        raise RecordingError(path, None, None, "no data rows")
    return rows


def _number(path: Path, rows: list[dict[str, str]], column: str, kind=float) -> np.ndarray:
    """Column ``column`` of ``rows`` as float64 (or int64 with ``kind=int``), every entry
    checked: a blank or non-numeric value is a ``RecordingError`` naming its row."""
    values = []
    for index, row in enumerate(rows, start=1):
        text = (row.get(column) or "").strip()
        try:
            value = float(text)
        except ValueError:
            raise RecordingError(path, column, index, f"{text!r} is not a number") from None
        if not math.isfinite(value) or (kind is int and value != int(value)):
            expected = "an integer" if kind is int else "a finite number"
            raise RecordingError(path, column, index, f"{text!r} is not {expected}")
        values.append(value)
    return np.asarray(values, dtype=np.int64 if kind is int else np.float64)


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
    """The vehicles of ``XX_tracksMeta.csv`` of the direction kept."""

    direction: int
    ids: np.ndarray
    all_ids: frozenset[int]
    is_truck: np.ndarray
    length: np.ndarray
    width: np.ndarray


def _vehicles(path: Path, direction: int | None) -> _Vehicles:
    rows = _rows(path, TRACKS_META)
    ids = _number(path, rows, "id", int)
    directions = _number(path, rows, "drivingDirection", int)
    for index, value in enumerate(directions, start=1):
        if value not in DIRECTIONS:
            problem = f"{value} is not a driving direction; expected 1 (upper lanes) or 2"
            raise RecordingError(path, "drivingDirection", index, problem)
    trucks = np.isin(np.array([row["class"].strip() for row in rows]), TRUCK_CLASSES)
    if direction is None:
        direction = int(directions[np.flatnonzero(trucks)[0]]) if trucks.any() else 2
    if direction not in set(directions.tolist()):
        present = sorted(set(directions.tolist()))
        problem = f"direction {direction!r} has no vehicle; the recording has {present}"
        raise RecordingError(path, "drivingDirection", None, problem)
    kept = directions == direction
    length = _number(path, rows, "width")  # highD: the box's width is the vehicle's length
    width = _number(path, rows, "height")  # and its height the vehicle's width
    return _Vehicles(
        direction, ids[kept], frozenset(ids.tolist()), trucks[kept], length[kept], width[kept]
    )


def _in_world_frame(
    path: Path, rows: list[dict[str, str]], direction: int, markings: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 4)`` ``[p_x, p_y, v, theta]`` of every row of ``XX_tracks.csv`` in the world's
    frame for ``direction`` (box centres, ``y`` from the right edge of travel), and the
    lane markings ``(L + 1,)`` ascending from 0, from the image ``markings`` of its side."""
    corner_x, corner_y = _number(path, rows, "x"), _number(path, rows, "y")
    centre_x = corner_x + 0.5 * _number(path, rows, "width")
    centre_y = corner_y + 0.5 * _number(path, rows, "height")
    velocity_x, velocity_y = _number(path, rows, "xVelocity"), _number(path, rows, "yVelocity")
    if direction == 2:  # towards +x; image y grows down, to the right of travel
        x, y, v_x, v_y = centre_x, markings[-1] - centre_y, velocity_x, -velocity_y
        lane_markings = markings[-1] - markings[::-1]
    else:  # towards -x; image y grows to the left of travel
        x, y, v_x, v_y = -centre_x, centre_y - markings[0], -velocity_x, velocity_y
        lane_markings = markings - markings[0]
    states = np.stack([x, y, np.hypot(v_x, v_y), np.arctan2(v_y, v_x)], axis=-1)
    return states, lane_markings


def read_recording(
    prefix: str | Path, direction: int | None = None, window: tuple[float, float] | None = None
) -> Recording:
    """The highD recording ``prefix`` (``DIR/XX``: the files ``DIR/XX_recordingMeta.csv``,
    ``DIR/XX_tracksMeta.csv`` and ``DIR/XX_tracks.csv``) in the world's frame, for the
    vehicles of ``direction`` (``DIRECTIONS``; None: that of the first truck, or 2 without
    one), at the file's frame rate (``Recording.resampled`` gives the env's ``dt``). With
    ``window`` ``(start, end)`` in s from the first frame, only those frames and the vehicles
    present in them (a whole recording is ``(frames, vehicles, 4)`` floats: about 0.7 GB
    for a 20-minute highD one).

    Raises:
        RecordingError: a file is missing, or a column (naming the file, the column and the
            row), or ``direction`` is not one the recording has.
    """
    prefix = Path(prefix)
    folder, name = prefix.parent, prefix.name
    meta_path = folder / f"{name}_recordingMeta.csv"
    tracks_path = folder / f"{name}_tracks.csv"
    meta = _rows(meta_path, RECORDING_META)[0]
    frame_rate = float(_number(meta_path, [meta], "frameRate")[0])
    if frame_rate <= 0:
        raise RecordingError(meta_path, "frameRate", 1, f"{frame_rate!r}: expected > 0 (Hz)")
    vehicles = _vehicles(folder / f"{name}_tracksMeta.csv", direction)
    side = "upperLaneMarkings" if vehicles.direction == 1 else "lowerLaneMarkings"
    markings = _markings(meta_path, meta[side], side)

    rows = _rows(tracks_path, TRACKS)
    frame = _number(tracks_path, rows, "frame", int)
    track = _number(tracks_path, rows, "id", int)
    unknown = np.flatnonzero(~np.isin(track, np.fromiter(vehicles.all_ids, np.int64)))
    if unknown.size:
        problem = f"vehicle {int(track[unknown[0]])} is not in {name}_tracksMeta.csv"
        raise RecordingError(tracks_path, "id", int(unknown[0]) + 1, problem)
    row_states, lane_markings = _in_world_frame(tracks_path, rows, vehicles.direction, markings)
    first = int(frame.min())
    mine = np.isin(track, vehicles.ids)
    if window is not None:
        start, end = window
        if not (0.0 <= start < end):
            raise ValueError(f"window = {window!r} is not allowed; expected 0 <= start < end (s)")
        mine &= (frame >= first + start * frame_rate) & (frame <= first + end * frame_rate)
    kept = np.isin(vehicles.ids, track[mine])
    vehicles = vehicles._replace(
        ids=vehicles.ids[kept],
        is_truck=vehicles.is_truck[kept],
        length=vehicles.length[kept],
        width=vehicles.width[kept],
    )
    if not mine.any():
        raise RecordingError(tracks_path, "frame", None, f"no frame in the window {window!r}")
    frames = np.arange(int(frame[mine].min()), int(frame[mine].max()) + 1)
    states = np.full((len(frames), len(vehicles.ids), 4), np.nan)
    present = np.zeros((len(frames), len(vehicles.ids)), dtype=bool)
    at = frame[mine] - frames[0]
    order = np.argsort(vehicles.ids)
    slots = order[np.searchsorted(vehicles.ids, track[mine], sorter=order)]
    states[at, slots] = row_states[mine]
    present[at, slots] = True
    return Recording(
        name=name,
        dataset="highD",
        frame_rate=frame_rate,
        direction=vehicles.direction,
        lane_markings=lane_markings,
        track_ids=vehicles.ids,
        is_truck=vehicles.is_truck,
        length=vehicles.length,
        width=vehicles.width,
        time=(frames - first) / frame_rate,  # from the recording's first frame
        states=states,
        present=present,
    )
