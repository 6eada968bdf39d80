"""The decision manager and the MPC truck policy (three controllers + decision manager)."""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.validation import check_integer, check_integers, check_number, check_numbers
from marl_highway.world import OBS
from policies.mpc import LaneController, Maneuver, MPCConfig, Solution
from policies.mpc.controller import NON_FINITE_PREDICTION
from policies.prediction import EgoPlan, Prediction, constant_velocity_prediction

logger = logging.getLogger(__name__)

PredictFunction = Callable[[np.ndarray, EgoPlan], Prediction]
"""``predict(history (H, K + 1, F), ego_plan) -> Prediction``: the planner's view of a
predictor (``coupling.Predictor`` is the full protocol)."""


@dataclass(frozen=True)
class DecisionConfig:
    """Weights of the decision manager (paper eq. decision-manager).

    ``J = q_e f_e^j + q_c f_c^j + q_s f_s^j``: ``f_e^j`` the controller's optimal cost,
    ``f_c^j = sum_i rho^i [H(i) != j]`` over the last ``memory`` decisions ``H(i)`` (newest
    ``i = 0``) whose target lane differs from ``j``'s, with forgetting factor ``rho``,
    ``f_s^j = (1 - (d / d_max)^gamma) [j != j*]`` with ``d`` the distance to the exit and
    ``j*`` the controller that leads towards the exit lane (``rc``; ``nc`` once in it).
    Sources of the defaults: ``docs/parameters.md``.
    """

    cost_weight: float = 1.0
    """``q_e``."""
    switch_weight: float = 50.0
    """``q_c`` per previous decision with another target lane."""
    memory: int = 10
    """``m``, previous decisions remembered."""
    forgetting: float = 0.9
    """``rho`` in [0, 1], weight of a decision ``i`` steps old is ``rho^i``."""
    exit_weight: float | None = None
    """``q_s``; None derives it from the planner (``derived_exit_weight``): twice the cost
    of a blocked lane change over the horizon, divided by ``f_s`` at the start, so that
    from the start the truck prefers the lane change, whose constraints let it only lean
    towards the marker (gauge) until the prediction shows a gap."""
    blocked_margin: float = 2.0
    """How many blocked lane changes' costs ``q_s f_s`` is worth at the start when
    ``exit_weight`` is derived."""
    exit_horizon: float = 2000.0
    """``d_max`` in m (larger than the initial distance to the exit)."""
    exit_exponent: float = 0.4
    """``gamma`` in [0, 1]."""

    def __post_init__(self) -> None:
        weights = ("cost_weight", "switch_weight", "exit_horizon", "blocked_margin")
        check_numbers(self, weights, positive=False)
        if self.exit_weight is not None:
            check_number("DecisionConfig", "exit_weight", self.exit_weight, minimum=0)
        check_integers(self, ("memory",), 0)
        check_number("DecisionConfig", "exit_exponent", self.exit_exponent, minimum=0, maximum=1)
        check_number("DecisionConfig", "forgetting", self.forgetting, minimum=0, maximum=1)


def exit_cost(distance_to_exit: float, config: DecisionConfig) -> float:
    """``1 - (d / d_max)^gamma``, clipped to [0, 1]: 0 far from the exit, 1 at it."""
    ratio = min(max(distance_to_exit / config.exit_horizon, 0.0), 1.0)
    return 1.0 - ratio**config.exit_exponent


def blocked_lane_change_cost(env: EnvConfig, controller: LaneController) -> float:
    """The objective of a lane change that stays blocked over the whole horizon: the joint
    held at the deepest lean the constraints allow beside a car centred in the target lane
    (its half width, the lateral margin ``d_y`` and the span ``d_w`` from the target lane's
    centre), at the reference speed: ``(N q_y + P_yy) e^2``."""
    problem = controller.problem
    lean_error = 0.5 * env.car.width + problem.config.lateral_margin + problem.span
    stages = problem.config.horizon * env.cost.lateral
    return float((stages + controller.terminal_matrix[1, 1]) * lean_error**2)


def derived_exit_weight(
    env: EnvConfig, controller: LaneController, config: DecisionConfig
) -> float:
    """``q_s`` such that ``q_s f_s`` at the truck's start (``exit_position`` ahead) is
    ``blocked_margin`` blocked lane changes (``blocked_lane_change_cost``)."""
    start = exit_cost(env.road.exit_position, config)
    return config.blocked_margin * blocked_lane_change_cost(env, controller) / max(start, 1e-9)


def decide(
    costs: dict[Maneuver, float],
    lane: int,
    distance_to_exit: float,
    history: Sequence[int],
    config: DecisionConfig,
) -> tuple[Maneuver, dict[Maneuver, float]]:
    """The decision and every controller's total decision cost.

    ``costs`` holds the optimal cost of each controller that was solved (inf if it failed);
    ``history`` the target lanes of the previous decisions, newest last.
    """
    desired = Maneuver.RIGHT if lane > 0 else Maneuver.KEEP
    remembered = list(history)[-config.memory :] if config.memory else []
    exit_term = exit_cost(distance_to_exit, config)
    totals: dict[Maneuver, float] = {}
    for maneuver, cost in costs.items():
        target = lane + maneuver.lane_offset
        switches = sum(
            config.forgetting**age
            for age, previous in enumerate(reversed(remembered))
            if previous != target
        )
        totals[maneuver] = (
            config.cost_weight * cost
            + config.switch_weight * switches
            + config.exit_weight * exit_term * (maneuver is not desired)
        )
    return min(totals, key=lambda m: (totals[m], list(Maneuver).index(m))), totals


@dataclass
class StepDiagnostics:
    """What the planner did on one control step."""

    decision: str
    lane: int
    costs: dict[str, float]
    decision_costs: dict[str, float]
    statuses: dict[str, str]
    iterations: dict[str, int]
    fallback: bool
    solver_failures: int
    solve_time: float
    step_time: float
    extra: dict[str, Any] = field(default_factory=dict)


class MPCTruckPolicy:
    """The truck on three NMPCs (keep lane, change left, change right) and a decision manager.

    ``act(observation)`` takes the truck's observation (see ``marl_highway.HighwayEnv``) and
    returns ``[delta (rad), a (m/s^2)]``. Each control step, for every controller that makes
    sense in the current lane: start from the shifted previous solution, ask ``predict`` for
    the surrounding vehicles conditioned on that shifted plan, solve, then let the decision
    manager pick. ``predict(history, ego_plan) -> Prediction`` is injected (default: constant
    velocity), with ``history`` the last ``history_length`` observations, newest last.

    A failed solve never raises: the controller falls back to its shifted previous plan; the
    failure is counted in ``solver_failures`` (a prediction with NaN or infinite states, on
    which no solve is tried, in ``prediction_failures``, logged once) and reported in
    ``diagnostics`` (a
    ``StepDiagnostics`` of the last step). If every controller fails the first input of the
    shifted plan of the last decision is applied (zero steering, gentle braking without
    one). Picklable: the solvers are rebuilt in the process that unpickles it.

    After each ``act``, for pictures and analysis: ``plans`` maps each controller of the
    step to its ``Solution`` (the shifted previous plan where a solve failed) and
    ``predictions`` to the ``Prediction`` its final plan was made against.
    """

    def __init__(
        self,
        env: EnvConfig,
        config: MPCConfig | None = None,
        decision: DecisionConfig | None = None,
        predict: PredictFunction | None = None,
        history_length: int = 10,
    ) -> None:
        if not isinstance(env, EnvConfig):
            raise ValueError(
                f"{type(self).__name__}.env = {env!r} is not allowed; expected the env's "
                "EnvConfig (env.config), from which the planner takes dt, limits and costs"
            )
        self.env = env
        self.road = env.road
        self.truck = env.truck
        self.config = MPCConfig() if config is None else config
        self.decision = DecisionConfig() if decision is None else decision
        self.predict = predict
        check_integer(type(self).__name__, "history_length", history_length, 1)
        self.history_length = history_length
        self.controllers = {m: LaneController(m, env, self.config) for m in Maneuver}
        if self.decision.exit_weight is None:
            weight = derived_exit_weight(env, self.controllers[Maneuver.RIGHT], self.decision)
            self.decision = replace(self.decision, exit_weight=weight)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous episode (plans, warm starts, decisions, counters)."""
        del seed  # the planner is deterministic
        self.history: deque[np.ndarray] = deque(maxlen=self.history_length)
        self.solutions: dict[Maneuver, Solution] = {}
        self.plans: dict[Maneuver, Solution] = {}
        self.predictions: dict[Maneuver, Prediction | None] = {}
        self.latest_prediction: Prediction | None = None
        self.decisions: list[int] = []
        self.previous_input = np.zeros(2)
        self.last_decision: Maneuver | None = None
        self.lane: int | None = None
        self.solver_failures = 0
        self.prediction_failures = 0
        self.diagnostics: StepDiagnostics | None = None

    # -- the pieces a coupled planner overrides -----------------------------------------------
    def begin_step(self, history: np.ndarray, x0: np.ndarray) -> None:
        """Called once per control step before the controllers plan (a hook for work that
        all controllers share, such as one decoupled prediction)."""

    def prediction_for(self, history: np.ndarray, plan: EgoPlan) -> Prediction:
        if self.predict is None:
            prediction = constant_velocity_prediction(history, plan, self.env.dt)
        else:
            prediction = self.predict(history, plan)
        self.latest_prediction = prediction
        return prediction

    def plan(
        self,
        controller: LaneController,
        x0: np.ndarray,
        lane: int,
        history: np.ndarray,
        guess: Solution | None,
    ) -> tuple[Solution, dict[str, Any]]:
        """One controller's plan for this step: predict along the shifted previous plan (or a
        straight cold-start plan), then solve once. Returns the solution and extra
        diagnostics (``solve_time``, s, when it solved more than once).
        ``coupling.PPDMPCPolicy`` replaces this with Algorithm 1."""
        plan = self.guess_plan(controller, x0, guess)
        prediction = self.prediction_for(history, plan)
        solution = controller.solve(
            x0, self.previous_input, lane, self.truck.reference_speed, prediction, guess
        )
        return solution, {}

    def guess_plan(
        self, controller: LaneController, x0: np.ndarray, guess: Solution | None
    ) -> EgoPlan:
        if guess is None:
            states, inputs, _ = controller.unpack(controller.initial_guess(x0))
        else:
            states, inputs = guess.states, guess.inputs
        return EgoPlan(states=states, inputs=inputs)

    # -- acting -------------------------------------------------------------------------------
    def act(self, observation: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        observation = np.asarray(observation, dtype=np.float32)
        self.history.append(observation)
        history = np.stack(self.history)
        own = observation[0].astype(np.float64)
        x0 = own[OBS["p_x"] : OBS["theta_2"] + 1]
        lane = int(self.road.lane_of(x0[1]))
        maneuvers = [Maneuver.KEEP]
        if lane < self.road.num_lanes - 1:
            maneuvers.append(Maneuver.LEFT)
        if lane > 0:
            maneuvers.append(Maneuver.RIGHT)

        self.begin_step(history, x0)
        solutions: dict[Maneuver, Solution] = {}
        predictions: dict[Maneuver, Prediction | None] = {}
        extras: dict[str, Any] = {}
        failures = bad_predictions = 0
        solve_time = 0.0
        for maneuver in maneuvers:
            controller = self.controllers[maneuver]
            previous = self.solutions.get(maneuver)
            guess = controller.shift(previous, x0) if previous is not None else None
            if guess is not None and lane != self.lane:
                # a new lane is a new problem (other references and constraints): the shifted
                # plan is still a good primal guess, its multipliers are not
                guess = replace(guess, lam_x=None, lam_g=None)
            self.latest_prediction = None
            solution, extra = self.plan(controller, x0, lane, history, guess)
            predictions[maneuver] = self.latest_prediction
            solve_time += extra.get("solve_time", solution.solve_time)
            if extra:
                extras[maneuver.value] = extra
            if not solution.success and solution.status == NON_FINITE_PREDICTION:
                bad_predictions += 1
                if not self.prediction_failures and bad_predictions == 1:
                    logger.warning(
                        "the predictor returned non-finite states for controller %s; the "
                        "controller falls back on its shifted plan (counted in "
                        "prediction_failures; logged once per episode)",
                        maneuver.value,
                    )
            elif not solution.success:
                failures += 1
            if not solution.success:
                # keep the shifted previous plan as this controller's plan and warm start
                if guess is not None:
                    solution = guess
            solutions[maneuver] = solution
        self.solver_failures += failures
        self.prediction_failures += bad_predictions

        costs = {
            m: (s.cost if s.status != "shifted" and np.isfinite(s.cost) else np.inf)
            for m, s in solutions.items()
        }
        distance = self.road.exit_position - x0[0]
        if all(np.isinf(c) for c in costs.values()):
            chosen = self.last_decision if self.last_decision in solutions else Maneuver.KEEP
            totals = dict.fromkeys(costs, np.inf)
            fallback = True
        else:
            chosen, totals = decide(costs, lane, distance, self.decisions, self.decision)
            fallback = False
        plan = solutions[chosen]
        if plan.inputs.shape[0] and np.all(np.isfinite(plan.inputs[0])):
            action = plan.inputs[0].copy()
        else:
            action = np.array([0.0, -1.0])
        self.solutions = {m: s for m, s in solutions.items() if s.lam_x is not None}
        self.plans, self.predictions = solutions, predictions
        self.decisions.append(lane + chosen.lane_offset)
        self.last_decision = chosen
        self.lane = lane
        self.previous_input = action
        self.diagnostics = StepDiagnostics(
            decision=chosen.value,
            lane=lane,
            costs={m.value: float(c) for m, c in costs.items()},
            decision_costs={m.value: float(c) for m, c in totals.items()},
            statuses={m.value: s.status for m, s in solutions.items()},
            iterations={m.value: s.iterations for m, s in solutions.items()},
            fallback=fallback or not solutions[chosen].success,
            solver_failures=failures,
            solve_time=solve_time,
            step_time=time.perf_counter() - start,
            extra=extras,
        )
        return action
