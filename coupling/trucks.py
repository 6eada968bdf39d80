"""The PP-DMPC truck (Algorithm 1 around each controller) and the decoupled DC-MPC baseline."""

from __future__ import annotations

from typing import Any

import numpy as np

from coupling.dmpc import DMPCConfig, predict_and_plan
from coupling.predictors import as_predictor
from marl_highway.config import RoadConfig, TruckConfig
from policies import DecisionConfig, LaneController, MPCConfig, MPCTruckPolicy, Solution


class DCMPCPolicy(MPCTruckPolicy):
    """DC-MPC, the paper's decoupled baseline: each controller plans once per step against
    ``predictor``'s prediction conditioned on its shifted previous plan.

    ``predictor`` is any ``coupling.Predictor`` (or a black box ``as_predictor`` accepts);
    the rest as ``policies.MPCTruckPolicy``. ``reset(seed)`` reseeds the predictor.
    """

    def __init__(
        self,
        predictor: Any,
        road: RoadConfig | None = None,
        truck: TruckConfig | None = None,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        history_length: int = 10,
    ) -> None:
        mpc = MPCConfig() if config is None else config
        self.predictor = as_predictor(predictor, mpc.dt)
        super().__init__(road, truck, mpc, decision, self.predictor, history_length)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        reset = getattr(getattr(self, "predictor", None), "reset", None)
        if callable(reset):
            reset(seed=seed)


class PPDMPCPolicy(DCMPCPolicy):
    """PP-DMPC: every controller runs Algorithm 1 (``coupling.dmpc``) between its planner and
    ``predictor`` before the decision manager picks among them.

    ``dmpc`` holds ``p_max``, the weights and ``epsilon``. ``diagnostics.extra[j]`` carries,
    per controller ``j``: ``iterations``, ``losses`` and ``termination`` (``"converged"``,
    ``"loss increased"``, ``"p_max reached"`` or ``"solver failure"``). With
    ``keep_iterates`` the last step's full ``DMPCResult`` per controller is kept in
    ``last_results`` (for figures).
    """

    def __init__(
        self,
        predictor: Any,
        road: RoadConfig | None = None,
        truck: TruckConfig | None = None,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        dmpc: DMPCConfig | None = None,
        history_length: int = 10,
        keep_iterates: bool = False,
    ) -> None:
        self.dmpc = DMPCConfig() if dmpc is None else dmpc
        self.keep_iterates = keep_iterates
        self.last_results: dict[str, Any] = {}
        super().__init__(predictor, road, truck, config, decision, history_length)

    def plan(
        self,
        controller: LaneController,
        x0: np.ndarray,
        lane: int,
        history: np.ndarray,
        guess: Solution | None,
    ) -> tuple[Solution, dict[str, Any]]:
        speed = self.truck.reference_speed

        def plan_for(prediction, warm):
            return controller.solve(x0, self.previous_input, lane, speed, prediction, warm)

        result = predict_and_plan(
            plan_for,
            lambda plan: self.prediction_for(history, plan),
            self.guess_plan(controller, x0, guess),
            guess,
            self.dmpc,
            self.keep_iterates,
        )
        if self.keep_iterates:
            self.last_results[controller.maneuver.value] = result
        extra = {
            "iterations": result.iterations,
            "losses": result.losses,
            "termination": result.termination,
            "solve_time": result.solve_time,
        }
        return result.solution, extra
