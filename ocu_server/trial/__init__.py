"""The Trial: the deterministic fixed-rate step that ties world, navigation, switching and tasks."""

from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import NO_INPUT, Event, OperatorInput, ScanSnapshot, TrialState

__all__ = ["NO_INPUT", "Event", "OperatorInput", "ScanSnapshot", "Trial", "TrialConfig",
           "TrialState"]
