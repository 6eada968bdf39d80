"""The learned predictor's network, in numpy: a multilayer perceptron per car from its
features (``features``) to its accelerations over the horizon, which ``integrate`` turns
into states with the cars' own model. Training (``train``) needs PyTorch; inference does
not, so the base install stays light.

Weights file (``.npz``): ``mean``, ``scale`` (the input normalisation), ``W0, b0, W1, b1,
...`` (float32; ``y = x W + b``, SiLU between layers), ``horizon``, ``accel_scale`` and
``meta`` (JSON: the command, seed and dataset that made them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from marl_highway.validation import require

WEIGHTS = Path(__file__).resolve().parent / "weights.npz"
"""The shipped weights (``docs/results/learned/README.md`` has the command that made them)."""


def silu(x: np.ndarray) -> np.ndarray:
    return x / (1.0 + np.exp(-x))


@dataclass(frozen=True, eq=False)
class Network:
    """Normalisation and layers of the predictor's MLP (float32 arrays)."""

    mean: np.ndarray
    scale: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    horizon: int
    accel_scale: float
    meta: dict[str, Any]

    @property
    def inputs(self) -> int:
        return self.weights[0].shape[0]

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Accelerations ``(M, N)`` m/s^2 for ``features (M, inputs)``."""
        features = np.asarray(features, dtype=np.float32)
        require(
            features.ndim == 2 and features.shape[1] == self.inputs,
            "Network",
            "features",
            f"an array of shape {features.shape}",
            f"expected shape (M, {self.inputs})",
        )
        h = (features - self.mean) / self.scale
        for index, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if index < len(self.weights) - 1:
                h = silu(h)
        return self.accel_scale * np.tanh(h)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {"mean": self.mean, "scale": self.scale}
        for index, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"W{index}"], arrays[f"b{index}"] = w, b
        np.savez(path, horizon=self.horizon, accel_scale=self.accel_scale,
                 meta=json.dumps(self.meta, sort_keys=True), **arrays)  # fmt: skip
        return path

    @classmethod
    def load(cls, path: str | Path = WEIGHTS) -> Network:
        with np.load(Path(path)) as data:
            layers = sum(1 for name in data.files if name.startswith("W"))
            return cls(
                mean=data["mean"].astype(np.float32),
                scale=data["scale"].astype(np.float32),
                weights=tuple(data[f"W{i}"].astype(np.float32) for i in range(layers)),
                biases=tuple(data[f"b{i}"].astype(np.float32) for i in range(layers)),
                horizon=int(data["horizon"]),
                accel_scale=float(data["accel_scale"]),
                meta=json.loads(str(data["meta"])),
            )
