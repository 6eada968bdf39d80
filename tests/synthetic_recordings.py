"""Small synthetic recordings in the highD format (nothing licensed is committed): written
at test time, with the format's traps (both directions, the width / height swap, the box's
upper-left corner in an image frame with +y down, ';'-separated markings, 0 neighbours,
frames from 0 or from 1)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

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
