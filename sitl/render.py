"""What a simulated camera sees: the scene's solids ray cast from the camera's true pose.

A pinhole camera (:class:`sitl.scene.SceneCamera`) at ``pos`` (ENU m about the site's origin)
facing compass bearing ``yaw_deg`` (0 north, 90 east) and pitched ``pitch_deg`` (0 level, up
positive: the gimbal's pitch), its horizon level (the gimbal holds roll).  Every pixel's ray is
cast against the ground (z = 0), each cylinder's wall and top and each prism's walls, top and
underside; the nearest hit is shaded by a fixed sun and coloured from the surface's texture.

The texture shows scale: every wall carries a line every 0.5 m of height and of the way round
(of arc length on a cylinder, from due north; along the outline on a prism), a heavier
one every metre, and at every metre of height its figure in metres above the origin ("12 m"),
repeated every 2 m round (anticlockwise seen from above, so the figures read from outside); so a picture shows which band of which surface it saw, and at what
scale, and a picture aimed wrong shows sky or ground.  numpy only; no file I/O.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont
from shapely import contains_xy
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from .scene import Scene, SceneCamera, SceneSolid

SKY, GROUND = -1, -2          # what a pixel saw, when not a solid (its index in the scene)
PX_PER_M = 40                 # texture resolution of the walls (texels a metre)
SUN = np.array([-0.45, 0.55, 0.70])
SUN = SUN / np.linalg.norm(SUN)   # toward the sun (ENU): high in the north-west (a southern-hemisphere noon-ish)
SKY_TOP, SKY_HORIZON = np.array([70, 120, 200]), np.array([190, 215, 240])
KIND_COLOUR = {"pier": (172, 168, 160), "deck": (150, 150, 145), "tree": (70, 110, 50), "pole": (120, 120, 125),
               "light_pole": (120, 120, 125), "power_pole": (125, 95, 70)}
DEFAULT_COLOUR = (160, 150, 140)


def camera_rays(camera: SceneCamera, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """(H, W, 3) unit ray directions (ENU) through every pixel's centre, row 0 the image's top."""
    w, h = camera.image_px
    th, tv = camera.half_tan
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    fwd = np.array([math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch), math.sin(pitch)])
    right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    up = np.cross(right, fwd)
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * th
    y = (1 - (np.arange(h) + 0.5) / h * 2) * tv
    d = fwd + x[None, :, None] * right + y[:, None, None] * up
    return d / np.linalg.norm(d, axis=2, keepdims=True)


@lru_cache(maxsize=64)
def _wall_texture(colour: tuple[int, int, int], length_m: float, base: float, top: float) -> np.ndarray:
    """(rows, cols, 3) uint8 texture of a wall ``length_m`` round, from ``base`` to ``top`` m;
    row 0 at ``top``."""
    cols = max(1, int(math.ceil(length_m * PX_PER_M)))
    rows = max(1, int(math.ceil((top - base) * PX_PER_M)))
    img = Image.new("RGB", (cols, rows), colour)
    d = ImageDraw.Draw(img)
    dark = tuple(int(c * 0.45) for c in colour)
    font = ImageFont.load_default(size=int(PX_PER_M * 0.35))
    k0 = math.ceil(base / 0.5)
    for k in range(k0, int(math.floor(top / 0.5)) + 1):
        z = k * 0.5
        r = int(round((top - z) * PX_PER_M))
        d.line([(0, r), (cols, r)], fill=dark, width=3 if k % 2 == 0 else 1)
        if k % 2 == 0:
            for s in np.arange(0.1, length_m - 0.9, 2.0):   # none across the seam at north
                d.text((int(s * PX_PER_M), r + 3), f"{z:.0f} m", fill=dark, font=font)
    for k in range(int(length_m / 0.5) + 1):
        c = int(round(k * 0.5 * PX_PER_M))
        d.line([(c, 0), (c, rows)], fill=dark, width=3 if k % 2 == 0 else 1)
    return np.asarray(img)


def _sample(tex: np.ndarray, s: np.ndarray, z: np.ndarray, top: float) -> np.ndarray:
    rows, cols = tex.shape[:2]
    r = np.clip(((top - z) * PX_PER_M).astype(int), 0, rows - 1)
    c = np.mod((s * PX_PER_M).astype(int), cols)
    return tex[r, c].astype(float)


def _ground(p: np.ndarray) -> np.ndarray:
    """Grass with a darker line every metre (ENU x, y)."""
    fx, fy = np.mod(p[:, 0], 1.0), np.mod(p[:, 1], 1.0)
    line = (fx < 0.04) | (fy < 0.04)
    col = np.empty((p.shape[0], 3))
    col[:] = (95, 135, 70)
    col[line] = (70, 95, 55)
    return col


class _Hits:
    """The nearest hit so far of every ray: distance, colour and normal."""

    def __init__(self, n: int):
        self.t = np.full(n, np.inf)
        self.col = np.zeros((n, 3))
        self.nrm = np.zeros((n, 3))
        self.what = np.full(n, SKY)
        self.solid = SKY

    def offer(self, idx: np.ndarray, t: np.ndarray, col: np.ndarray, nrm: np.ndarray) -> None:
        better = t < self.t[idx]
        i = idx[better]
        self.t[i], self.col[i], self.nrm[i] = t[better], col[better], nrm[better]
        self.what[i] = self.solid


def _cylinder(s: SceneSolid, o: np.ndarray, d: np.ndarray, hits: _Hits) -> None:
    a, b = s.centre
    colour = KIND_COLOUR.get(s.kind, DEFAULT_COLOUR)
    ox, oy = o[0] - a, o[1] - b
    dx, dy = d[:, 0], d[:, 1]
    qa = dx * dx + dy * dy
    qb = 2 * (ox * dx + oy * dy)
    qc = ox * ox + oy * oy - s.radius ** 2
    disc = qb * qb - 4 * qa * qc
    ok = (disc >= 0) & (qa > 1e-12)
    idx = np.nonzero(ok)[0]
    if idx.size:
        t = (-qb[idx] - np.sqrt(disc[idx])) / (2 * qa[idx])
        z = o[2] + t * d[idx, 2]
        keep = (t > 0) & (z >= s.base) & (z <= s.top)
        idx, t, z = idx[keep], t[keep], z[keep]
        x, y = ox + t * dx[idx], oy + t * dy[idx]
        round_m = np.mod(-np.arctan2(x, y), 2 * math.pi) * s.radius   # anticlockwise from north
        tex = _wall_texture(colour, 2 * math.pi * s.radius, s.base, s.top)
        nrm = np.stack([x / s.radius, y / s.radius, np.zeros_like(x)], axis=1)
        hits.offer(idx, t, _sample(tex, round_m, z, s.top), nrm)
    _caps(s, o, d, hits, colour, lambda x, y: (x - a) ** 2 + (y - b) ** 2 <= s.radius ** 2)


def _caps(s: SceneSolid, o, d, hits: _Hits, colour, inside) -> None:
    for z_cap, up in ((s.top, 1.0), (s.base, -1.0)):
        if z_cap <= 0.0 or (up > 0 and o[2] <= z_cap) or (up < 0 and o[2] >= z_cap):
            continue   # a cap faces the camera only from its own side
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z_cap - o[2]) / d[:, 2]
        idx = np.nonzero(t > 0)[0]
        if not idx.size:
            continue
        t = t[idx]
        x, y = o[0] + t * d[idx, 0], o[1] + t * d[idx, 1]
        m = inside(x, y)
        idx, t, x, y = idx[m], t[m], x[m], y[m]
        col = np.empty((idx.size, 3))
        col[:] = colour
        grid = (np.mod(x, 1.0) < 0.03) | (np.mod(y, 1.0) < 0.03)
        col[grid] *= 0.6
        nrm = np.zeros((idx.size, 3))
        nrm[:, 2] = up
        hits.offer(idx, t, col, nrm)


def _prism(s: SceneSolid, o: np.ndarray, d: np.ndarray, hits: _Hits) -> None:
    colour = KIND_COLOUR.get(s.kind, DEFAULT_COLOUR)
    poly = orient(Polygon(s.footprint))              # anticlockwise: the figures read from outside
    ring = list(poly.exterior.coords)
    lengths = [math.dist(ring[k], ring[k + 1]) for k in range(len(ring) - 1)]
    tex = _wall_texture(colour, sum(lengths), s.base, s.top)
    along0 = 0.0
    dx, dy = d[:, 0], d[:, 1]
    for k in range(len(ring) - 1):
        p, q = np.array(ring[k]), np.array(ring[k + 1])
        ex, ey = q - p
        den = dx * ey - dy * ex                      # cross(d, e)
        wx, wy = p[0] - o[0], p[1] - o[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / den
            u = (wx * dy - wy * dx) / den
        ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        idx = np.nonzero(ok)[0]
        if idx.size:
            t, u = t[idx], u[idx]
            z = o[2] + t * d[idx, 2]
            keep = (z >= s.base) & (z <= s.top)
            idx, t, u, z = idx[keep], t[keep], u[keep], z[keep]
            n = np.array([ey, -ex, 0.0]) / max(lengths[k], 1e-9)
            nrm = np.repeat(n[None, :], idx.size, axis=0)
            facing = (d[idx] @ n) > 0                 # the wall seen from inside: flip for shading
            nrm[facing] *= -1
            hits.offer(idx, t, _sample(tex, along0 + u * lengths[k], z, s.top), nrm)
        along0 += lengths[k]
    _caps(s, o, d, hits, colour, lambda x, y: contains_xy(poly, x, y))


def _in_view(s: SceneSolid, o: np.ndarray, fwd: np.ndarray, half_diag: float) -> bool:
    """False only when the solid's bounding sphere lies wholly outside the camera's view cone."""
    if s.shape == "cylinder":
        c2, r2 = np.array(s.centre), s.radius
    else:
        fp = np.array(s.footprint)
        lo, hi = fp.min(axis=0), fp.max(axis=0)
        c2, r2 = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    c = np.array([c2[0], c2[1], (s.base + s.top) / 2])
    r = math.hypot(r2, (s.top - s.base) / 2)
    v = c - o
    dist = float(np.linalg.norm(v))
    if dist <= r:
        return True
    angle = math.acos(max(-1.0, min(1.0, float(v @ fwd) / dist)))
    return angle <= half_diag + math.asin(r / dist)


def render(scene: Scene, pos, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """(H, W, 3) uint8 image the scene's camera takes at ``pos`` (ENU m) facing ``yaw_deg``
    (compass deg) pitched ``pitch_deg`` (deg, up positive)."""
    return render_seen(scene, pos, yaw_deg, pitch_deg)[0]


def render_seen(scene: Scene, pos, yaw_deg: float, pitch_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`render`'s image and (H, W) what each pixel saw: the solid's index in the scene,
    :data:`SKY` or :data:`GROUND`."""
    cam = scene.camera
    w, h = cam.image_px
    d = camera_rays(cam, yaw_deg, pitch_deg).reshape(-1, 3)
    o = np.asarray(pos, dtype=float)
    hits = _Hits(d.shape[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -o[2] / d[:, 2]
    g = np.nonzero((d[:, 2] < 0) & (tg > 0))[0]
    gp = o[None, :] + tg[g, None] * d[g]
    hits.solid = GROUND
    hits.offer(g, tg[g], _ground(gp), np.repeat(np.array([[0.0, 0.0, 1.0]]), g.size, axis=0))
    fwd = camera_rays(SceneCamera(cam.sensor_mm, cam.focal_mm, (1, 1)), yaw_deg, pitch_deg)[0, 0]
    half_diag = math.atan(math.hypot(*cam.half_tan))
    for k, s in enumerate(scene.solids):
        hits.solid = k
        if _in_view(s, o, fwd, half_diag):
            (_cylinder if s.shape == "cylinder" else _prism)(s, o, d, hits)
    lit = 0.45 + 0.55 * np.clip(hits.nrm @ SUN, 0.0, 1.0)
    img = hits.col * lit[:, None]
    sky = ~np.isfinite(hits.t)
    up = np.clip(d[sky, 2], 0.0, 1.0)[:, None]
    img[sky] = SKY_HORIZON + (SKY_TOP - SKY_HORIZON) * np.sqrt(up)
    haze = np.clip((hits.t - 60.0) / 200.0, 0.0, 0.6)[:, None]   # far ground fades toward the horizon's colour
    img = np.where(sky[:, None], img, img * (1 - haze) + SKY_HORIZON * haze)
    return np.clip(img, 0, 255).astype(np.uint8).reshape(h, w, 3), hits.what.reshape(h, w)


def sky_fraction(image: np.ndarray) -> float:
    """The share of an image's pixels that are sky (blue above green and red), 0..1."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return float(np.mean((b > r + 25) & (b > g + 5)))


__all__ = ["render", "render_seen", "camera_rays", "sky_fraction", "PX_PER_M", "SKY", "GROUND"]
