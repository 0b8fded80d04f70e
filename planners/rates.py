"""What a second of planning buys, as data: the measured :class:`PlanningRates` and the
plans a planning time pays for (:func:`plans_in`). Below every planner and the calibration
that measures the rates (:mod:`planners.calibration`), so that each can read them."""

from __future__ import annotations

import math
from dataclasses import dataclass

RATE_NAMES = ("plans_per_second", "plans_per_start", "plans_per_ipopt_start")


@dataclass(frozen=True)
class PlanningRates:
    """Work per second on this machine at one horizon (:mod:`planners.calibration` measures it)."""

    plans_per_second: float
    plans_per_start: float
    plans_per_ipopt_start: float | None = None

    def per_start(self, solver: str) -> float:
        """The plans one start of ``solver`` (``newton`` or ``ipopt``) costs."""
        rate = self.plans_per_ipopt_start if solver == "ipopt" else self.plans_per_start
        if rate is None:
            raise ValueError("these planning rates have no IPOPT figure; run rover-ipp calibrate")
        return rate


def plans_in(seconds: float, rates: PlanningRates) -> int:
    """Scored plans that ``seconds`` of planning buys."""
    return int(math.floor(seconds * rates.plans_per_second))
