"""The PP-DMPC truck (Algorithm 1 around each controller) and the decoupled DC-MPC baseline.

Both use the same planner (``policies.MPCTruckPolicy``) and the same predictor; they differ
only in how the prediction and the plan meet (paper Sec. VI-B).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from coupling.dmpc import DMPCConfig, predict_and_plan
from coupling.exchange import PlanExchange
from coupling.predictors import as_predictor
from marl_highway.config import EnvConfig
from marl_highway.validation import check_choice, require
from policies import (
    DecisionConfig,
    LaneController,
    MPCConfig,
    MPCTruckPolicy,
    Prediction,
    Solution,
    keep_lane_plan,
)

CONDITIONINGS = ("keep-lane", "previous-plan")
"""What DC-MPC conditions its prediction on: ``keep-lane``, a constant-velocity keep-lane
extrapolation of the measured truck state (the default, decoupled as in the paper), or
``previous-plan``, each controller's shifted previous plan (Algorithm 1 stopped after its
first plan)."""


class PredictingTruckPolicy(MPCTruckPolicy):
    """The MPC truck with a predictor (``coupling.Predictor`` or a black box that
    ``as_predictor`` accepts); ``reset(seed)`` reseeds the predictor. The rest as
    ``policies.MPCTruckPolicy``: ``env`` is the env's ``EnvConfig``.

    Among several trucks (``coupling.exchange``): ``agent`` is this truck's agent id and
    ``exchange`` the run's ``PlanExchange``; after each step the chosen plan is published on
    it. A ``TruckAwarePredictor`` learns the other trucks' trajectories at the start of each
    step; ``diagnostics.extra["other_trucks"]`` then reports ``reads``, ``fallbacks`` and
    ``policy_time_s`` so far in the episode.
    """

    def __init__(
        self,
        predictor: Any,
        env: EnvConfig,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        history_length: int = 10,
        agent: str | None = None,
        exchange: PlanExchange | None = None,
    ) -> None:
        self.predictor = as_predictor(predictor, env.dt)
        self.agent = agent
        self.exchange = exchange
        require(
            exchange is None or agent is not None,
            type(self).__name__,
            "agent",
            agent,
            "expected the truck's agent id when it publishes on an exchange",
        )
        super().__init__(env, config, decision, self.predictor, history_length)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.step_index = 0
        reset = getattr(getattr(self, "predictor", None), "reset", None)
        if callable(reset):
            reset(seed=seed)
        if getattr(self, "exchange", None) is not None:
            self.exchange.reset()  # every truck resets it before any step: idempotent

    def act(self, observation: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        other_trucks = getattr(self.predictor, "other_trucks", None)
        if other_trucks is not None:
            other_trucks.update(observation, self.step_index)
        looked = time.perf_counter() - start
        action = super().act(observation)
        if self.exchange is not None:
            plan = self.plans[self.last_decision]
            self.exchange.publish(self.agent, self.step_index, plan.states, plan.inputs)
        self.step_index += 1
        if other_trucks is not None and self.diagnostics is not None:
            self.diagnostics.step_time += looked
            self.diagnostics.extra["other_trucks"] = {
                "mode": other_trucks.mode,
                "reads": other_trucks.reads,
                "fallbacks": other_trucks.fallbacks,
                "policy_time_s": other_trucks.policy_time_s,
            }
        return action


class DCMPCPolicy(PredictingTruckPolicy):
    """DC-MPC, the paper's decoupled baseline: the prediction is made before, and
    independently of, the plan. Each step, ``predictor`` predicts once, conditioned on an
    ego trajectory the planner did not produce (``conditioning``, see ``CONDITIONINGS``),
    and every controller plans once against that prediction."""

    def __init__(
        self,
        predictor: Any,
        env: EnvConfig,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        history_length: int = 10,
        conditioning: str = "keep-lane",
        agent: str | None = None,
        exchange: PlanExchange | None = None,
    ) -> None:
        check_choice(type(self).__name__, "conditioning", conditioning, CONDITIONINGS)
        self.conditioning = conditioning
        self.step_prediction: Prediction | None = None
        super().__init__(predictor, env, config, decision, history_length, agent, exchange)

    def begin_step(self, history: np.ndarray, x0: np.ndarray) -> None:
        if self.conditioning == "keep-lane":
            ego = keep_lane_plan(x0, self.config.horizon, self.env.dt)
            self.step_prediction = self.prediction_for(history, ego)

    def plan(
        self,
        controller: LaneController,
        x0: np.ndarray,
        lane: int,
        history: np.ndarray,
        guess: Solution | None,
    ) -> tuple[Solution, dict[str, Any]]:
        if self.conditioning == "previous-plan":
            return super().plan(controller, x0, lane, history, guess)
        solution = controller.solve(
            x0, self.previous_input, lane, self.truck.reference_speed, self.step_prediction, guess
        )
        return solution, {}


class PPDMPCPolicy(PredictingTruckPolicy):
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
        env: EnvConfig,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        dmpc: DMPCConfig | None = None,
        history_length: int = 10,
        keep_iterates: bool = False,
        agent: str | None = None,
        exchange: PlanExchange | None = None,
    ) -> None:
        self.dmpc = DMPCConfig() if dmpc is None else dmpc
        self.keep_iterates = keep_iterates
        self.last_results: dict[str, Any] = {}
        super().__init__(predictor, env, config, decision, history_length, agent, exchange)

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
