"""The experimenter-console service: register, start in order, trigger, mark, abort, retry, TLX."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.service import (
    AbortTrial,
    ErrorOut,
    ExperimentService,
    MarkEvent,
    RegisterParticipant,
    StartTrial,
    Trigger,
)
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.trial.types import OperatorInput

TLX = {"ratings": {"mental": 20, "physical": 10, "temporal": 30, "performance": 20,
                   "effort": 40, "frustration": 0}}


def test_console_flow() -> None:
    store = Store(":memory:")
    store.create_study(parse_study({"name": "c", "arena": "training", "training": None,
                                    "localisation": "truth",
                                    "conditions": [{"name": "HI", "mode": "hi"},
                                                   {"name": "MI", "mode": "mi"}]}))
    svc = ExperimentService(store)
    with pytest.raises(ValidationError):
        RegisterParticipant(code="Jane Doe")
    p = svc.register("c", RegisterParticipant(code="P7"))
    assert [t.condition for t in p.trials] == ["HI", "MI"]
    with pytest.raises(StudyError) as ei:
        svc.start("c", StartTrial(participant="P7", trial_id=p.trials[1].id))
    assert ErrorOut.of(ei.value).code == "out_of_order"
    with pytest.raises(StudyError) as ei:
        svc.start("c", StartTrial(participant="P8"))
    assert ei.value.code == "unknown_participant"

    run = svc.start("c", StartTrial(participant="P7"))
    with pytest.raises(StudyError) as ei:  # a second trial at once
        svc.start("c", StartTrial(participant="P7", trial_id=p.trials[1].id, force=True))
    assert ei.value.code == "trial_running"
    for _ in range(10):
        run.recorder.record(run.trial.snapshot(), run.trial.step(OperatorInput()))
    svc.mark(run, MarkEvent(label="task_start"))
    prompt = svc.trigger(run, Trigger(kind="task", task="mental_rotation"))
    assert prompt is not None and len(prompt["content"]["cards"]) == 10
    with pytest.raises(StudyError, match="still open"):
        svc.trigger(run, Trigger(kind="task"))
    svc.trigger(run, Trigger(kind="noise", duration_s=2.0))
    for _ in range(10):
        run.recorder.record(run.trial.snapshot(), run.trial.step(OperatorInput()))
    done = svc.abort(run, AbortTrial(reason="participant asked to stop"))
    assert done.status == "aborted"
    log = store.load_log(done.id)
    types = [e["type"] for e in log.events]
    assert "task_prompt" in types and types.count("mark") == 3
    assert len(log.task_items) == 10
    assert svc.submit_tlx(done.id, TLX).raw == pytest.approx(20.0)
    status = svc.status("c")
    assert status.participants[0].next_trial is None  # the aborted slot needs a retry
    again = svc.retry(done.id)
    assert again.attempt == 2 and svc.participant("c", "P7").next_trial == again
    m = svc.metrics(done.id)
    assert m["task_count"] == 1 and m["task_missed"] == 10 and m["tlx_raw"] == 20.0
