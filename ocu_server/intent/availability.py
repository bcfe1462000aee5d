"""The operator's cognitive availability: a stand-in for the original's head-pose camera.

Original (FOLLOWUPS.md section 2, [DG]): a webcam and a CNN estimate the operator's head yaw;
``|smoothed yaw|`` (deg) is the *cognitive availability* CA: small = looking at the OCU
(available), large = turned to a side task (unavailable; the rule bases use CA > 18 deg).
Smoothing per detected face frame: the cumulative mean for the first 25 frames, then an EMA with
factor 0.03.

Here there is no camera. Each sample says where the operator's attention is:

- live sessions (the browser, ``operator_state`` message): ``focus`` = ``ocu`` (the OCU's map /
  teleop area has focus), ``task`` (the secondary-task panel has focus) or ``other``; ``visible``
  (page visibility) and ``idle_s`` (time since the last key/mouse/gamepad input, s);
- headless runs (the simulated operator): attention is on the secondary task while a task prompt
  is open (stated assumption: operators turn to the task as soon as it is shown), else on the OCU.
  An operator may also send samples itself through :class:`~ocu_server.trial.types.OperatorInput`.

A sample maps to a yaw-like raw value: ``attending_deg`` (0) when the focus is on the OCU, the
page is visible and the operator was active within ``idle_away_s``; else ``away_deg`` (35 deg,
assumption: a head turned to a second screen/paper at the operator's side, the scale of
FOLLOWUPS.md's worked case (e)). ``idle_s`` grows with simulated time between samples. The raw
value is sampled at ``rate_hz`` (5 Hz: the camera frame rate is NOT FOUND; assumption) and
smoothed exactly like [DG]. Filter time constant at 5 Hz: ~1/0.03 samples = 6.6 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Focus = Literal["ocu", "task", "other"]


class OperatorStateConfig(BaseModel):
    """Parameters of the cognitive-availability signal (units: deg, s, Hz)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_hz: float = Field(5.0, gt=0.0, description="samples per second fed to the filter")
    attending_deg: float = Field(0.0, ge=0.0, le=90.0,
                                 description="raw value while attending the OCU (deg)")
    away_deg: float = Field(35.0, ge=0.0, le=90.0,
                            description="raw value while attention is elsewhere (deg)")
    warmup_samples: int = Field(25, ge=0, description="cumulative-mean samples [DG]")
    ema: float = Field(0.03, gt=0.0, le=1.0, description="EMA factor after warm-up [DG]")
    idle_away_s: float = Field(15.0, gt=0.0,
                               description="no input for this long counts as away (s)")
    unavailable_deg: float = Field(18.0, ge=0.0,
                                   description="CA above this is shown/logged as unavailable "
                                               "(the rule bases' own terms decide)")


@dataclass(frozen=True, slots=True)
class OperatorStateSample:
    """One attention sample. ``idle_s``: time since the operator's last input (s) at ``t``."""

    focus: Focus = "ocu"
    visible: bool = True
    idle_s: float = 0.0
    source: Literal["browser", "simulated"] = "browser"


class AvailabilityFilter:
    """[DG]'s smoothing: cumulative mean for the first ``warmup`` samples, then an EMA."""

    def __init__(self, warmup: int = 25, ema: float = 0.03) -> None:
        self.warmup = warmup
        self.ema = ema
        self.reset()

    def reset(self) -> None:
        self.value = 0.0
        self._sum = 0.0
        self.count = 0

    def update(self, x: float) -> float:
        """Add one raw sample (deg); returns the smoothed value (deg)."""
        if not math.isfinite(x):
            raise ValueError(f"availability sample must be finite, got {x!r}")
        self.count += 1
        if self.count <= self.warmup:
            self._sum += x
            self.value = self._sum / self.count
        else:
            self.value = self.ema * x + (1.0 - self.ema) * self.value
        return self.value


class OperatorStateTracker:
    """Holds the latest attention sample and the smoothed cognitive availability (deg)."""

    def __init__(self, config: OperatorStateConfig | None = None) -> None:
        self.config = cfg = config or OperatorStateConfig()
        self.filter = AvailabilityFilter(cfg.warmup_samples, cfg.ema)
        self._sample: OperatorStateSample | None = None
        self._sample_t = 0.0
        self.raw_deg = cfg.attending_deg
        self.focus: Focus = "ocu"
        self.source = "simulated"

    def receive(self, t: float, sample: OperatorStateSample) -> None:
        """A sample from the operator (browser or simulated operator) at sim time ``t``."""
        if not math.isfinite(sample.idle_s) or sample.idle_s < 0.0:
            raise ValueError(f"idle_s must be finite and >= 0, got {sample.idle_s!r}")
        self._sample, self._sample_t = sample, t

    @property
    def has_samples(self) -> bool:
        return self._sample is not None

    def update(self, t: float, task_open: bool) -> float:
        """One filter sample at sim time ``t``; ``task_open``: a secondary-task prompt is open
        (the headless fallback when no sample was ever received). Returns CA (deg)."""
        cfg = self.config
        s = self._sample
        if s is None:
            self.focus = "task" if task_open else "ocu"
            away = task_open
            self.source = "simulated"
        else:
            idle = s.idle_s + max(0.0, t - self._sample_t)
            self.focus = s.focus
            away = s.focus != "ocu" or not s.visible or idle >= cfg.idle_away_s
            self.source = s.source
        self.raw_deg = cfg.away_deg if away else cfg.attending_deg
        return self.filter.update(self.raw_deg)

    @property
    def availability_deg(self) -> float:
        """Smoothed CA (deg): 0 = attending the OCU."""
        return self.filter.value

    @property
    def available(self) -> bool:
        return self.filter.value <= self.config.unavailable_deg

    def to_dict(self) -> dict[str, Any]:
        """For the OCU and the log."""
        return {"availability_deg": round(self.filter.value, 4), "raw_deg": self.raw_deg,
                "available": self.available, "focus": self.focus, "source": self.source}
