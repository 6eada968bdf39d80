"""The PP-DMPC truck (Algorithm 1 around each controller) and the decoupled DC-MPC baseline.

Both use the same planner (``policies.MPCTruckPolicy``) and the same predictor; they differ
only in how the prediction and the plan meet (paper Sec. VI-B).
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np

from coupling.dmpc import DMPCConfig, loss_components, predict_and_plan
from coupling.exchange import PlanExchange
from coupling.predictors import as_predictor
from marl_highway.config import EnvConfig
from marl_highway.validation import check_choice, require
from policies import (
    DecisionConfig,
    EgoPlan,
    LaneController,
    MPCConfig,
    MPCTruckPolicy,
    Prediction,
    Solution,
    keep_lane_plan,
)

TWIN_STREAM = 0x4E4F495345
"""Mixed into the episode's seed for the noise-floor twin's stream ("NOISE")."""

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
    ``"loss increased"``, ``"p_max reached"`` or ``"solver failure"``) and
    ``first_loss``, the four terms of ``L^1`` (``coupling.dmpc.LOSS_COMPONENTS``). With
    ``keep_iterates`` the last step's full ``DMPCResult`` per controller is kept in
    ``last_results`` (for figures). With ``measure_noise_floor`` each run also reports
    ``noise_floor``: the prediction terms of the loss, ``w (|Xh_a - Xh_b| + |Uh_a -
    Uh_b|)``, between two predictions on the run's initial plan by a twin of the predictor
    with a noise stream of its own (so the episode itself is unchanged): what ``L^1`` would
    be if the plan did not move at all.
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
        measure_noise_floor: bool = False,
    ) -> None:
        self.dmpc = DMPCConfig() if dmpc is None else dmpc
        self.keep_iterates = keep_iterates
        self.measure_noise_floor = measure_noise_floor
        self.last_results: dict[str, Any] = {}
        self.twin: Any = None
        super().__init__(predictor, env, config, decision, history_length, agent, exchange)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.twin = None
        if getattr(self, "measure_noise_floor", False):
            self.twin = copy.deepcopy(self.predictor)
            reset = getattr(self.twin, "reset", None)
            if callable(reset):
                twin_seed = None
                if seed is not None:
                    twin_seed = int(
                        np.random.SeedSequence([seed, TWIN_STREAM]).generate_state(1)[0]
                    )
                reset(seed=twin_seed)

    def noise_floor(self, history: np.ndarray, plan: EgoPlan) -> float:
        """The prediction terms of the loss between two twin predictions on ``plan``; its
        time is kept out of the step's (``diagnostics.step_time``)."""
        start = time.perf_counter()
        first, second = self.twin(history, plan), self.twin(history, plan)
        _, weight = self.dmpc.weights(first.num_vehicles)
        terms = loss_components(first, second, plan, plan)
        self.floor_time += time.perf_counter() - start
        return float(weight * (terms[0] + terms[1]))

    def act(self, observation: np.ndarray) -> np.ndarray:
        self.floor_time = 0.0
        action = super().act(observation)
        if self.floor_time and self.diagnostics is not None:
            self.diagnostics.step_time -= self.floor_time
        return action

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

        initial_plan = self.guess_plan(controller, x0, guess)
        result = predict_and_plan(
            plan_for,
            lambda plan: self.prediction_for(history, plan),
            initial_plan,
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
            "first_loss": list(result.first_loss),
        }
        if self.twin is not None:
            extra["noise_floor"] = self.noise_floor(history, initial_plan)
        return result.solution, extra
