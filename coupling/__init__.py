"""Coupling prediction and planning: the predictor protocol (Pi), the predictors, the DMPC
iteration of Algorithm 1, the PP-DMPC and DC-MPC trucks, the registry and the command line.
"""

from coupling.dmpc import DMPCConfig, DMPCResult, predict_and_plan
from coupling.predictors import (
    ConstantVelocityPredictor,
    ModelPredictor,
    PolicyPredictor,
    Predictor,
    PredictorAdapter,
    as_predictor,
)
from coupling.registry import (
    CONTROLLERS,
    PREDICTORS,
    make_policies,
    make_predictor,
    make_truck_policy,
)
from coupling.trucks import DCMPCPolicy, PPDMPCPolicy

__all__ = [
    "CONTROLLERS",
    "PREDICTORS",
    "ConstantVelocityPredictor",
    "DCMPCPolicy",
    "DMPCConfig",
    "DMPCResult",
    "ModelPredictor",
    "PPDMPCPolicy",
    "PolicyPredictor",
    "Predictor",
    "PredictorAdapter",
    "as_predictor",
    "make_policies",
    "make_predictor",
    "make_truck_policy",
    "predict_and_plan",
]
