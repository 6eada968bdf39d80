"""``LearnedPredictor``: the network's accelerations for every car, integrated by the cars'
own model, behind the predictor protocol (``coupling.predictors``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupling.learned.features import car_features, integrate
from coupling.learned.model import WEIGHTS, Network
from marl_highway.config import EnvConfig
from marl_highway.validation import require
from policies.prediction import EgoPlan, Prediction, prediction_from_rows


class LearnedPredictor:
    """``predictor(history, ego_plan) -> Prediction`` from a trained ``Network`` (default:
    the shipped weights). Deterministic: the same inputs give the same prediction; it uses
    the newest observation only. ``config`` is the env's (road, ``dt``, the cars' limit);
    the plan's horizon must be the one the network was trained for."""

    def __init__(self, config: EnvConfig, weights: str | Path | Network = WEIGHTS) -> None:
        self.config = config
        self.network = weights if isinstance(weights, Network) else Network.load(weights)

    def reset(self, seed: int | None = None) -> None:
        """Stateless."""

    def __call__(self, history: np.ndarray, ego_plan: EgoPlan) -> Prediction:
        history = np.asarray(history)
        require(
            history.ndim == 3 and history.shape[-1] > 0,
            "LearnedPredictor",
            "history",
            f"an array of shape {history.shape}",
            "expected (H, K + 1, F) observations, newest last",
        )
        require(
            ego_plan.horizon == self.network.horizon and ego_plan.states.shape[1] == 5,
            "LearnedPredictor",
            "ego_plan",
            f"a plan of states {ego_plan.states.shape}",
            f"expected states ({self.network.horizon + 1}, 5): the network was trained for "
            f"N = {self.network.horizon}",
        )
        features, rows = car_features(history[-1], ego_plan, self.config.road, self.config.dt)
        if rows.shape[0] == 0:
            empty = np.zeros((ego_plan.horizon + 1, 0, 4))
            return prediction_from_rows(rows, empty, np.zeros((ego_plan.horizon, 0, 2)))
        accelerations = self.network(features).T  # (N, M)
        states, inputs = integrate(rows, accelerations, self.config.dt, self.config.car.max_accel)
        return prediction_from_rows(rows, states, inputs)
