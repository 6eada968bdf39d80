"""Everything that maps an observation to an action: the Policy protocol, cooperative IDM
and the truck's NMPC (three controllers and a decision manager).

Imports ``marl_highway``, never ``coupling``.
"""

from marl_highway.drivers import DriverParams
from marl_highway.policy import BatchPolicy, Policy, ReportingPolicy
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
from policies.truck import DecisionConfig, MPCTruckPolicy, StepDiagnostics, decide

__all__ = [
    "BatchPolicy",
    "CooperativeIDMPolicy",
    "DecisionConfig",
    "DriverParams",
    "EgoPlan",
    "IDMConfig",
    "LaneController",
    "MPCConfig",
    "MPCTruckPolicy",
    "Maneuver",
    "Policy",
    "Prediction",
    "ReportingPolicy",
    "Solution",
    "StepDiagnostics",
    "constant_velocity_prediction",
    "cooperative_idm_controls",
    "decide",
    "keep_lane_plan",
    "keep_lane_truck_policy",
    "world_controls",
]
