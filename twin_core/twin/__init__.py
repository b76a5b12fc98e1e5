"""The online twin of one vessel: its state (:mod:`~twin_core.twin.state`), the steps of a pass
(:mod:`~twin_core.twin.steps`), the pass (:mod:`~twin_core.twin.online`) and the prediction
(:mod:`~twin_core.twin.prediction`)."""

from twin_core.twin.online import EstimationBudget, TwinTools, VesselContext, estimation_due, update
from twin_core.twin.prediction import Prediction, predict
from twin_core.twin.state import TwinConfig, TwinRevision

__all__ = [
    "EstimationBudget",
    "Prediction",
    "TwinConfig",
    "TwinRevision",
    "TwinTools",
    "VesselContext",
    "estimation_due",
    "predict",
    "update",
]
