"""What the simulated cameras can see: the site's solids and the camera, as a small JSON file.

The GCS writes it beside a simulated fleet's truth logs (``scene.json``, from the mission: see
``gcs.sim.fleet_launch.write_scene``) and every simulated vehicle reads it, so :mod:`sitl` needs
nothing of :mod:`planning` or :mod:`gcs` to render a picture (:mod:`sitl.render`).

Frame: ENU metres about the site's origin (``origin``: lat, lon deg, alt m AMSL).  A cylinder
is its centre (east, north), radius, base and top (m above the origin); a prism or slab its
footprint (a ring of [east, north]) extruded from base to top.  The camera: sensor width and
height (mm), focal length (mm) and the size its images are written at (px).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class SceneSolid:
    label: str
    kind: str
    shape: str                                   # "cylinder", "prism" or "slab"
    base: float                                  # m above the origin
    top: float
    centre: tuple[float, float] | None = None    # cylinder: (east, north) m
    radius: float = 0.0                          # cylinder: m
    footprint: tuple[tuple[float, float], ...] = ()  # prism/slab: the ring (east, north) m


@dataclass(frozen=True)
class SceneCamera:
    sensor_mm: tuple[float, float] = (6.17, 4.55)
    focal_mm: float = 2.77
    image_px: tuple[int, int] = (400, 300)       # the size the simulator writes (a tenth of a HERO4's)

    @property
    def half_tan(self) -> tuple[float, float]:
        return (self.sensor_mm[0] / 2 / self.focal_mm, self.sensor_mm[1] / 2 / self.focal_mm)


@dataclass(frozen=True)
class Scene:
    origin: tuple[float, float, float]
    solids: tuple[SceneSolid, ...] = ()
    camera: SceneCamera = field(default_factory=SceneCamera)

    def to_dict(self) -> dict:
        return {"origin": list(self.origin),
                "camera": {"sensor_mm": list(self.camera.sensor_mm), "focal_mm": self.camera.focal_mm,
                           "image_px": list(self.camera.image_px)},
                "solids": [{k: v for k, v in {"label": s.label, "kind": s.kind, "shape": s.shape, "base": s.base,
                                              "top": s.top, "centre": list(s.centre) if s.centre else None,
                                              "radius": s.radius or None,
                                              "footprint": [list(p) for p in s.footprint] or None}.items()
                            if v is not None} for s in self.solids]}

    @classmethod
    def from_dict(cls, d: dict) -> "Scene":
        cam = d.get("camera", {})
        solids = tuple(SceneSolid(label=str(s["label"]), kind=str(s.get("kind", "other")), shape=str(s["shape"]),
                                  base=float(s["base"]), top=float(s["top"]),
                                  centre=tuple(map(float, s["centre"])) if s.get("centre") else None,
                                  radius=float(s.get("radius", 0.0)),
                                  footprint=tuple(tuple(map(float, p)) for p in s.get("footprint", ())))
                       for s in d.get("solids", ()))
        camera = SceneCamera(sensor_mm=tuple(map(float, cam.get("sensor_mm", (6.17, 4.55)))),
                             focal_mm=float(cam.get("focal_mm", 2.77)),
                             image_px=tuple(map(int, cam.get("image_px", (400, 300)))))
        return cls(origin=tuple(map(float, d["origin"])), solids=solids, camera=camera)

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def read(cls, path: str | Path) -> "Scene":
        return cls.from_dict(json.loads(Path(path).read_text()))


__all__ = ["Scene", "SceneSolid", "SceneCamera"]
