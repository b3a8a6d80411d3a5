"""Random sites for the cost tests: cylinders with safe radii varying along the path, and three
polygon solids (one prism standing on the ground, two slabs overhead).  ENU metres."""

from __future__ import annotations

import numpy as np

from planning.site import polygon_solid


def random_cylinders_and_solids(rng: np.random.Generator, L: int, skew: float = 1.0, K: int = 6):
    """(obs (K, 4) [east, north, radius, height], safe radii (L, K), [prism, slab, slab]).

    Each solid's footprint is a quadrilateral w x d m whose far edge starts ``skew * w`` east of
    its corner (1.0: a rectangle; less: a trapezium, so no edge is axis-aligned but one)."""
    obs = np.column_stack([rng.uniform(0, 50, K), rng.uniform(0, 40, K), rng.uniform(0.1, 2, K),
                           rng.uniform(5, 15, K)])
    sr = obs[None, :, 2] + rng.uniform(1.0, 4.0, (L, K))
    solids = []
    for j in range(3):
        cx, cy = rng.uniform(0, 50), rng.uniform(0, 40)
        w, d = rng.uniform(1, 6, 2)
        base = 0.0 if j == 0 else rng.uniform(6, 12)
        solids.append(polygon_solid(f"s{j}", "wall", "prism" if base == 0 else "slab",
                                    [(cx, cy), (cx + w, cy), (cx + w * skew, cy + d), (cx, cy + d)], base, base + 2))
    return obs, sr, solids
