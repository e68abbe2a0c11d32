"""DJRC+'s options (defaults chosen here, see docs/djrc_plus.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .common import IterativeOptions
from .fbs_objectives import FbsObjectiveName


class DjrcPlusOptions(IterativeOptions):
    """DJRC+ options (defaults chosen here, see docs/djrc_plus.md)."""

    max_iter: int = Field(200, ge=0, description="most outer iterations")
    rate_margin: float = Field(1e-3, ge=0, lt=1, description="UAVs aim at SINR (1 + this) times the R_min SINR")
    damping: float = Field(1.0, gt=0, le=1, description="share of the way to its best position a UAV moves")
    settle_m: float = Field(0.01, gt=0, description="stop when no UAV and not the FBS moved more than this [m]")
    patience: int = Field(10, ge=1, description="stop when the best feasible objective has not risen for this long")
    stall_rtol: float = Field(1e-6, ge=0, description="a rise smaller than this share does not count")
    fbs_start: Literal["predicted", "centroid"] = Field(
        "predicted", description="FBS start: the best predicted candidate, or eq. (15)'s target centroid"
    )
    fbs_starts: int = Field(
        8, ge=0, description="FBS start candidates above the most central targets, besides eq. (15)'s centroid"
    )
    fbs_polish: int = Field(4, ge=1, description="how many of the best-scored FBS starts are improved")
    fbs_start_steps: int = Field(20, ge=0, description="ascent steps of the predicted objective per FBS start")
    fbs_objective: FbsObjectiveName = Field(
        "sensing", description="what the FBS maximises: sensing (default), sum_rate (P2), max_min_rate, least_power"
    )
    start: Literal["spread", "layers"] = Field(
        "spread",
        description="UAVs of targets closer than d_g start pushed apart at height d_g (spread) or stacked as in DJRC",
    )
