"""What the truck's planner did on one control step, as typed, frozen reports.

``MPCTruckPolicy.diagnostics`` is a ``StepReport`` after each ``act``; metrics, overlays and
figures read its fields. The per-controller part (``ControllerReport``) says which plan the
controller produced and the prediction that plan was made against; a coupling that iterates
plan and prediction (Algorithm 1) adds its statistics (``IterationReport``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from policies.mpc import Maneuver, Solution
from policies.prediction import EgoPlan, Prediction


@dataclass(frozen=True)
class PlanIterates:
    """Every iterate of a plan-and-predict iteration, for figures (kept on request only).

    ``plans``: each planning step's ``Solution``; ``predictions``: ``Xh^0, Xh^1, ...``;
    ``ego_plans``: the (blended) ego iterates ``X_e^0, X_e^1, ...``."""

    plans: tuple[Solution, ...]
    predictions: tuple[Prediction, ...]
    ego_plans: tuple[EgoPlan, ...]


@dataclass(frozen=True)
class IterationReport:
    """How a coupling that alternates planning and predicting reached one controller's plan.

    ``iterations``: planning steps made; ``losses``: the loss after each (``L^1, L^2,
    ...``); ``termination``: why it stopped (``coupling.dmpc``: ``"converged"``, ``"loss
    increased"``, ``"p_max reached"``, ``"solver failure"``); ``first_loss``: the terms of
    ``L^1`` (empty when the first plan failed); ``noise_floor``: the prediction terms of the
    loss between two predictions on the initial plan (None unless measured); ``iterates``:
    every iterate (None unless kept)."""

    iterations: int
    losses: tuple[float, ...]
    termination: str
    first_loss: tuple[float, ...] = ()
    noise_floor: float | None = None
    iterates: PlanIterates | None = field(default=None, repr=False)

    @property
    def converged(self) -> bool:
        return self.termination == "converged"


@dataclass(frozen=True)
class PlanOutcome:
    """What a coupling returns for one controller on one step: the ``solution`` (failed
    ones included: the policy falls back), the ``prediction`` that solution was planned
    against (None where no prediction was made), ``solve_time`` (s, over every solve of the
    step), ``untimed_s`` (s spent on diagnostics that are not part of the control step, such
    as the noise floor) and the iteration statistics (None for a single solve)."""

    solution: Solution
    prediction: Prediction | None
    solve_time: float
    iteration: IterationReport | None = None
    untimed_s: float = 0.0


@dataclass(frozen=True)
class ControllerReport:
    """One controller on one step: its ``plan`` (the shifted previous plan where the solve
    failed), the ``prediction`` the plan was made against, its ``status`` (IPOPT's, or
    ``"shifted"``), the solver's iterations and ``solve_time`` (s), and ``iteration`` (the
    coupling's statistics, or None)."""

    plan: Solution = field(repr=False)
    prediction: Prediction | None = field(repr=False)
    status: str
    solve_time: float
    iteration: IterationReport | None = None


@dataclass(frozen=True)
class OtherTrucksReport:
    """How a truck among several has predicted the others so far in the episode: the
    ``mode`` (``coupling.exchange.TRUCK_PREDICTIONS``), ``reads`` (other-truck predictions
    made), ``fallbacks`` (of them, replaced by constant velocity) and ``policy_time_s``
    (s spent running the other trucks' policies)."""

    mode: str
    reads: int
    fallbacks: int
    policy_time_s: float


@dataclass(frozen=True)
class StepReport:
    """What the planner did on one control step.

    ``decision``: the chosen controller (``Maneuver`` value: ``nc``, ``lc``, ``rc``);
    ``lane``: the truck's lane; per controller (by value) ``costs`` (optimal cost, inf where
    it failed), ``decision_costs`` (the decision manager's totals), ``statuses`` and
    ``iterations`` (the solver's); ``fallback``: no controller produced a fresh plan that was
    followed; ``solver_failures`` and ``prediction_failures`` this step; ``sqp_fallbacks``:
    controllers whose SQP stopped short and IPOPT solved (``MPCConfig.lane_change_solver``);
    ``solve_time`` and ``step_time`` in s; ``controllers``: each controller's ``ControllerReport``;
    ``other_trucks``: the view of the other trucks (None alone on the road)."""

    decision: str
    lane: int
    costs: dict[str, float]
    decision_costs: dict[str, float]
    statuses: dict[str, str]
    iterations: dict[str, int]
    fallback: bool
    solver_failures: int
    prediction_failures: int
    solve_time: float
    step_time: float
    controllers: dict[str, ControllerReport] = field(default_factory=dict, repr=False)
    other_trucks: OtherTrucksReport | None = None
    sqp_fallbacks: int = 0

    @property
    def maneuver(self) -> Maneuver:
        """The chosen controller."""
        return Maneuver(self.decision)

    @property
    def plan(self) -> Solution:
        """The chosen controller's plan."""
        return self.controllers[self.decision].plan

    @property
    def prediction(self) -> Prediction | None:
        """The prediction the chosen plan was made against."""
        return self.controllers[self.decision].prediction

    def iteration_reports(self) -> list[IterationReport]:
        """The controllers' iteration statistics, in the order they were planned."""
        return [c.iteration for c in self.controllers.values() if c.iteration is not None]


StepDiagnostics = StepReport
"""The former name of ``StepReport``."""
