"""Configuration of the switchers (EMICS.md defaults = the 2017 experiment behaviour).

Rate scaling: the filter is specified at ``reference_rate_hz`` (5 Hz, alpha 0.06, time
constant ~3.2 s). At another ``rate_hz`` the *time constant* is kept, not alpha:
``alpha_eff = 1 - (1 - alpha) ** (reference_rate_hz / rate_hz)`` (so n ticks at the new rate
decay like the same duration at the reference rate), and the warm-up keeps its *duration*:
``warmup_ticks_eff = round(warmup_ticks * rate_hz / reference_rate_hz)``. The lockout is a
duration (s) converted to ``round(lockout_s * rate_hz)`` switcher ticks. At the reference rate
alpha and warm-up are used exactly as given (no float round trip).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field


class _FilterConfig(BaseModel):
    """Parameters shared by the fuzzy and the threshold switcher."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_hz: float = Field(5.0, gt=0.0, description="switcher tick rate (Hz)")
    reference_rate_hz: float = Field(5.0, gt=0.0,
                                     description="rate at which alpha/warm-up are specified (Hz)")
    alpha: float = Field(0.06, gt=0.0, le=1.0, description="EMA weight at the reference rate")
    warmup_ticks: int = Field(16, ge=0, description="warm-up length at the reference rate")
    lockout_s: float = Field(10.0, ge=0.0, description="no decisions after a switch (s)")
    error_clamp: float | None = Field(0.1, gt=0.0,
                                      description="raw error clamp (m/s); None = no clamp")
    gate_on_goal: bool = Field(True, description="freeze the switcher while no goal is active")

    @property
    def dt(self) -> float:
        """Switcher tick period (s)."""
        return 1.0 / self.rate_hz

    @property
    def effective_alpha(self) -> float:
        """EMA weight at ``rate_hz`` keeping the reference time constant."""
        if self.rate_hz == self.reference_rate_hz:
            return self.alpha
        return float(1.0 - (1.0 - self.alpha) ** (self.reference_rate_hz / self.rate_hz))

    @property
    def effective_warmup_ticks(self) -> int:
        """Warm-up length in ticks at ``rate_hz`` (same duration as at the reference rate)."""
        if self.rate_hz == self.reference_rate_hz:
            return self.warmup_ticks
        return round(self.warmup_ticks * self.rate_hz / self.reference_rate_hz)

    @property
    def lockout_ticks(self) -> int:
        """Lockout length in switcher ticks."""
        return round(self.lockout_s * self.rate_hz)


class EmicsConfig(_FilterConfig):
    """The fuzzy switcher (EMICS). ``fll_path`` None = the shipped ``emics.fll``."""

    fll_path: Path | None = Field(None, description="FLL rule base; None = shipped emics.fll")


class ThresholdConfig(_FilterConfig):
    """The paper's first, rejected design: switch when E > threshold (no clamp, no gating)."""

    warmup_ticks: int = Field(25, ge=0, description="warm-up length at the reference rate")
    threshold: float = Field(0.07, gt=0.0, description="switch when E > threshold (m/s)")
    error_clamp: float | None = Field(None, gt=0.0,
                                      description="raw error clamp (m/s); None = no clamp")
    gate_on_goal: bool = Field(False, description="freeze the switcher while no goal is active")
