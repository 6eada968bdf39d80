"""Rows per second of ``read_recording`` on synthetic highD and exiD recordings of a given
size (written by the tests' generator into a scratch folder).

    python benchmarks/read_recording.py [--vehicles 400] [--frames 500] [--repeats 3]

A 20-minute highD recording has about 1.2 million rows, an exiD one a few hundred thousand to
a million; the read is linear in the rows (one pass of ``csv``, each needed column parsed by
numpy at once, every row projected onto the exiD road's reference line in chunks).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from marl_highway.recordings import read_recording
from marl_highway.recordings.synthetic import (
    EXID_LANE,
    LOWER,
    ExidVehicle,
    Vehicle,
    write_exid,
    write_highd,
)


def best_seconds(prefix: Path, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        read_recording(prefix)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=400)
    parser.add_argument("--frames", type=int, default=500, help="frames per vehicle")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows = args.vehicles * args.frames
    spread = 4 * args.frames  # vehicles enter over four lifetimes
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        highd = [
            Vehicle(k + 1, "Truck" if k % 10 == 0 else "Car", 2, 4.5, 1.8, rng.uniform(0, 100),
                    LOWER[0] + 3.75 * rng.uniform(0.5, 2.5), rng.uniform(20, 35),
                    first=int(rng.integers(0, spread)), frames=args.frames)
            for k in range(args.vehicles)
        ]  # fmt: skip
        exid = [
            ExidVehicle(k + 1, "truck" if k % 10 == 0 else "car", 4.5, 1.8,
                        s0=rng.uniform(-100, 100), r0=EXID_LANE * rng.uniform(0.5, 1.5),
                        speed=rng.uniform(20, 35), first=int(rng.integers(0, spread)),
                        frames=args.frames)
            for k in range(args.vehicles)
        ]  # fmt: skip
        for name, prefix in [
            ("highD", write_highd(folder / "highd", "01", highd)),
            ("exiD", write_exid(folder / "exid" / "data", "00", exid)),
        ]:
            seconds = best_seconds(prefix, args.repeats)
            print(f"{name:6s} {rows:9,d} rows: {seconds:6.2f} s, {rows / seconds:10,.0f} rows/s")


if __name__ == "__main__":
    main()
