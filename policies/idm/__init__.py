"""Cooperative IDM traffic: longitudinal IDM with a graded answer to the truck's intention
to merge, and lane-centre keeping.

Where things are: ``law`` (the formulas, ``IDMConfig`` and the law's numpy functions),
``kernel`` (the same law compiled with numba, for simulation and prediction), ``reference``
(the numpy implementation over whole scenes, which the kernel is checked against) and
``policy`` (``CooperativeIDMPolicy``, the keep-lane baseline truck).
"""

from policies.idm.kernel import (
    LAW,
    LAW_FIELDS,
    idm_kernel,
    law_vector,
    rollout_kernel,
    world_idm_kernel,
)
from policies.idm.law import (
    YIELD_LAWS,
    IDMConfig,
    ahead_closeness,
    behind_share,
    graded_answer,
    idm_acceleration,
    idm_terms,
    truck_intention,
)
from policies.idm.policy import (
    CooperativeIDMPolicy,
    cooperative_idm_controls,
    keep_lane_truck_policy,
    world_controls,
)
from policies.idm.reference import cooperative_idm_controls_reference

__all__ = [
    "LAW",
    "LAW_FIELDS",
    "YIELD_LAWS",
    "CooperativeIDMPolicy",
    "IDMConfig",
    "ahead_closeness",
    "behind_share",
    "cooperative_idm_controls",
    "cooperative_idm_controls_reference",
    "graded_answer",
    "idm_acceleration",
    "idm_kernel",
    "idm_terms",
    "keep_lane_truck_policy",
    "law_vector",
    "rollout_kernel",
    "truck_intention",
    "world_controls",
    "world_idm_kernel",
]
