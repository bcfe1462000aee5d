"""ocu_server.intent: operator state (cognitive availability) and operator intent (BOIR).

Inputs to the switchers (``switching/switchers``), streamed to the OCU and logged. See
``/work/shared/reference/FOLLOWUPS.md`` sections 2 and 4.
"""

from ocu_server.intent.availability import (
    AvailabilityFilter,
    OperatorStateConfig,
    OperatorStateSample,
    OperatorStateTracker,
)
from ocu_server.intent.boir import Boir, BoirConfig, IntentEstimator, MaxPosteriorSmoother

__all__ = [
    "AvailabilityFilter",
    "Boir",
    "BoirConfig",
    "IntentEstimator",
    "MaxPosteriorSmoother",
    "OperatorStateConfig",
    "OperatorStateSample",
    "OperatorStateTracker",
]
