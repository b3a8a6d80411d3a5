"""Intermediate waypoints (IWPs) in gaps between obstacle pairs (paper, Eq. 10).

For obstacles p, q with centres C_p, C_q and radii r_p, r_q, the line C_p C_q meets the circles
at P_p = C_p + r_p u and P_q = C_q - r_q u (u the unit vector from C_p to C_q).  The gap width
d_pq = |C_q - C_p| - r_p - r_q is the smallest surface-to-surface distance, and the IWP is the
midpoint of P_p P_q when the gap admits one UAV but not the whole formation:

    2 r_Q <= d_pq < 2 r^S_F

(the paper compares d_pq with radii; a gap must be at least one UAV's safe *diameter* wide to be
flown through, and narrower than the formation's safe diameter to need a reconfiguration).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .site import SiteGeometry, gap_points


@dataclass(frozen=True)
class GapGeometry:
    """A gap between obstacles ``p`` and ``q`` (indices into the site's solids), ENU metres."""

    p: int
    q: int
    width: float
    """d_pq, surface-to-surface (m)."""
    iwp: np.ndarray
    """(2,) midpoint of P_p P_q: the IWP C_j."""
    normal: np.ndarray
    """(2,) unit vector from C_p to C_q (across the gap)."""
    axis: np.ndarray
    """(2,) unit vector along the passage (normal rotated +90 degrees); sign not yet chosen."""


def gap_geometry(site: SiteGeometry, p: int, q: int) -> GapGeometry:
    """Geometry of the gap between solids p and q of a site (their footprints, ENU m).

    For two cylinders this is Eq. 10 as the module says; with a polygon footprint P_p, P_q are
    the nearest points of the two footprints (:func:`planning.site.gap_points`), so the width is
    still the smallest surface-to-surface distance and the IWP its midpoint."""
    a, b = site.solids[p], site.solids[q]
    pp, pq = gap_points(a, b)
    delta = pq - pp
    width = float(np.linalg.norm(delta))
    u = delta / width
    return GapGeometry(p=p, q=q, width=width, iwp=0.5 * (pp + pq), normal=u, axis=np.array([-u[1], u[0]]))


def is_iwp_gap(width: float, r_q: float, formation_safe_radius: float) -> bool:
    """Eq. 10's condition: wide enough for one UAV, too narrow for the formation."""
    return 2.0 * r_q <= width < 2.0 * formation_safe_radius


def find_iwps(site: SiteGeometry, r_q: float, formation_safe_radius: float) -> list[GapGeometry]:
    """Every pair of ground-standing solids whose gap satisfies Eq. 10, with its IWP (ordered by
    pair index; touching or overlapping footprints make no gap)."""
    out = []
    ground = [k for k, s in enumerate(site.solids) if not s.overhead]
    for p, q in itertools.combinations(ground, 2):
        try:
            g = gap_geometry(site, p, q)
        except ValueError:
            continue
        if is_iwp_gap(g.width, r_q, formation_safe_radius):
            out.append(g)
    return out
