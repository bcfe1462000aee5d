"""The one exception type of the experiments layer: a machine-readable ``code`` and a one-line
human ``message`` (what the experimenter console and the CLI show)."""

from __future__ import annotations

from typing import Any


class StudyError(Exception):
    """A refused experiment operation. Nothing was written when this is raised.

    ``code`` is stable (for clients): ``unknown_study``, ``study_exists``, ``unknown_participant``,
    ``participant_exists``, ``bad_participant_code``, ``unknown_trial``, ``out_of_order``,
    ``trial_running``, ``bad_status``, ``bad_answer``, ``bad_tlx``, ``bad_study``,
    ``no_trials``, ``export_format``, ``db``.
    """

    def __init__(self, code: str, message: str, **details: Any) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.details = details

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for API error answers."""
        return {"code": self.code, "message": self.message, **self.details}
