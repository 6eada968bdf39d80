"""Everything that maps an observation to an action: the Policy protocol, cooperative IDM
and the truck's NMPC (three controllers and a decision manager).

Imports ``marl_highway``, never ``coupling``.
"""

from marl_highway.drivers import DriverParams
from marl_highway.policy import BatchPolicy, Policy, ReportingPolicy
from policies.decision import DecisionConfig, decide
from policies.idm import (
    CooperativeIDMPolicy,
    IDMConfig,
    cooperative_idm_controls,
    keep_lane_truck_policy,
    world_controls,
)
from policies.mpc import LaneController, Maneuver, MPCConfig, Solution
from policies.prediction import (
    EgoPlan,
    Prediction,
    constant_velocity_prediction,
    keep_lane_plan,
)
from policies.reports import (
    ControllerReport,
    IterationReport,
    OtherTrucksReport,
    PlanIterates,
    PlanOutcome,
    StepDiagnostics,
    StepReport,
)
from policies.truck import Coupling, MPCTruckPolicy, PlanningStep, PredictAlongPlan, initial_plan

__all__ = [
    "BatchPolicy",
    "ControllerReport",
    "CooperativeIDMPolicy",
    "Coupling",
    "DecisionConfig",
    "DriverParams",
    "EgoPlan",
    "IDMConfig",
    "IterationReport",
    "LaneController",
    "MPCConfig",
    "MPCTruckPolicy",
    "Maneuver",
    "OtherTrucksReport",
    "PlanIterates",
    "PlanOutcome",
    "PlanningStep",
    "Policy",
    "PredictAlongPlan",
    "Prediction",
    "ReportingPolicy",
    "Solution",
    "StepDiagnostics",
    "StepReport",
    "constant_velocity_prediction",
    "cooperative_idm_controls",
    "decide",
    "initial_plan",
    "keep_lane_plan",
    "keep_lane_truck_policy",
    "world_controls",
]
