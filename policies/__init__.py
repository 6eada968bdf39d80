"""Everything that maps an observation to an action: the Policy protocol, cooperative IDM and
(next) the truck's NMPC. Imports ``marl_highway``, never ``coupling``."""

from marl_highway.scenario import DriverParams
from policies.base import Policy
from policies.idm import (
    CooperativeIDMPolicy,
    IDMConfig,
    cooperative_idm_controls,
    keep_lane_truck_policy,
    world_controls,
)

__all__ = [
    "CooperativeIDMPolicy",
    "DriverParams",
    "IDMConfig",
    "Policy",
    "cooperative_idm_controls",
    "keep_lane_truck_policy",
    "world_controls",
]
