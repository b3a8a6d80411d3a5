"""What positioning a plan needs, and the separation limit under position uncertainty.

Each vehicle flies its *estimated* position onto the plan, so two vehicles' estimated separation
stays near the planned one while their true separation is off by the error of one receiver
relative to the other.  The GCS cannot see that error; it can only know how large it may be, from
each receiver's reported 1-sigma horizontal accuracy h_acc.  Taking the two receivers' errors as
independent (conservative: receivers under the same sky share part of theirs), the relative error
has 1-sigma sqrt(h_a^2 + h_b^2), and the pair is kept apart by

    limit(a, b) = 2 r_Q + separation_abort_margin + k * sqrt(h_a^2 + h_b^2)

with k = ``execution.positioning.sigma`` (3: a true approach closer than 2 r_Q then needs an error
beyond 3 sigma).  A plan whose smallest planned separation d_min is below that limit cannot be
flown safely with those receivers: it needs h_acc <= (d_min - 2 r_Q - margin) / (k sqrt 2) on
every vehicle, and the least fix class whose typical accuracy meets it (:data:`TYPICAL_H_ACC`).
Metres throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# GPS_RAW_INT fix types of the fix classes a mission can require
FIX_LEVEL = {"3d": 3, "dgps": 4, "rtk_float": 5, "rtk_fixed": 6}
FIX_LABEL = {3: "3-D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}
# typical 1-sigma horizontal accuracy of each class (m): a u-blox standalone, SBAS/DGPS, RTK
TYPICAL_H_ACC = {"3d": 1.2, "dgps": 0.7, "rtk_float": 0.35, "rtk_fixed": 0.03}


def fix_label(fix_type: int) -> str:
    return FIX_LABEL.get(fix_type, {0: "no GPS", 1: "no fix", 2: "2-D"}.get(fix_type, f"fix {fix_type}"))


def uncertainty(h_a: float, h_b: float, sigma: float) -> float:
    """k-sigma relative position uncertainty of two receivers (m); an unknown accuracy (NaN)
    counts as the worst class's."""
    h_a = TYPICAL_H_ACC["3d"] if not math.isfinite(h_a) else h_a
    h_b = TYPICAL_H_ACC["3d"] if not math.isfinite(h_b) else h_b
    return sigma * math.hypot(h_a, h_b)


def separation_limit(base_limit: float, h_a: float, h_b: float, sigma: float) -> float:
    """The separation two vehicles must keep, as measured: ``base_limit`` (2 r_Q + margin) plus
    their k-sigma relative uncertainty (m)."""
    return base_limit + uncertainty(h_a, h_b, sigma)


def spacing_for(h_acc: float, sigma: float) -> float:
    """The extra spacing (m) a formation needs for receivers of accuracy ``h_acc`` (1 sigma)."""
    return sigma * math.sqrt(2.0) * h_acc


@dataclass(frozen=True)
class PositioningNeed:
    """What the plan needs of every vehicle's positioning."""

    required_fix: str | None     # 3d | dgps | rtk_float | rtk_fixed; None: no class is good enough
    max_h_acc: float             # m, 1 sigma; <= 0: the plan's spacing leaves no room at all
    sigma: float
    min_planned_separation: float
    base_limit: float            # 2 r_Q + separation_abort_margin
    derived: bool                # True when taken from the plan, not stated by the mission

    @property
    def fix_level(self) -> int:
        return FIX_LEVEL.get(self.required_fix or "rtk_fixed", 6)

    @property
    def flyable(self) -> bool:
        return self.required_fix is not None and self.max_h_acc > 0

    def describe(self) -> str:
        if not self.flyable:
            return (f"no positioning is good enough: the plan's smallest separation {self.min_planned_separation:.2f} m "
                    f"leaves {self.min_planned_separation - self.base_limit:.2f} m above the {self.base_limit:.2f} m "
                    f"abort limit for a {self.sigma:g}-sigma position uncertainty")
        return (f"{FIX_LABEL[FIX_LEVEL[self.required_fix]]} or better and h_acc <= {self.max_h_acc:.2f} m "
                f"(smallest planned separation {self.min_planned_separation:.2f} m, abort limit {self.base_limit:.2f} m "
                f"+ {self.sigma:g} sigma)")

    def to_dict(self) -> dict:
        return {"required_fix": self.required_fix, "max_h_acc": round(self.max_h_acc, 3), "sigma": self.sigma,
                "min_planned_separation": round(self.min_planned_separation, 3),
                "base_limit": round(self.base_limit, 3), "derived": self.derived, "text": self.describe()}


def positioning_need(min_planned_separation: float, base_limit: float, sigma: float, *,
                     required_fix: str | None = None, max_h_acc: float | None = None) -> PositioningNeed:
    """The positioning a plan needs: the mission's statement where it makes one, and never less
    than the plan's spacing demands."""
    room = min_planned_separation - base_limit
    derived_max = room / (sigma * math.sqrt(2.0))
    h = derived_max if max_h_acc is None else min(max_h_acc, derived_max)
    fix = None
    for name in ("3d", "dgps", "rtk_float", "rtk_fixed"):
        if TYPICAL_H_ACC[name] <= h:
            fix = name
            break
    if required_fix is not None and fix is not None and FIX_LEVEL[required_fix] > FIX_LEVEL[fix]:
        fix = required_fix  # the mission asks for more than the spacing needs
    return PositioningNeed(fix, h, sigma, min_planned_separation, base_limit,
                           derived=required_fix is None and max_h_acc is None)
