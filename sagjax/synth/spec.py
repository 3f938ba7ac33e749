"""Scene description: `SceneSpec` (everything but the seed), `Scene` (a
rendered photo with its record and truth) and camera intrinsics helpers."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

_DEFAULT_CAMERA: dict[str, Any] = {
    "fx": 1650.0,
    "fy": 1650.0,
    "cx": 999.5,
    "cy": 749.5,
    "width": 2000,
    "height": 1500,
    "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
}


# ============================================================================
# Scene description.


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines a synthetic photo except the random seed.

    **Camera:** `camera` = intrinsics dict {fx, fy, cx, cy, width, height,
    dist = [k1, k2, p1, p2, k3]} (pixels); pose `position_m` (world, metres),
    `yaw_deg`, `pitch_deg`, `roll_deg` (see the module docstring).

    **Conductor:** attachment points `end1_m`, `end2_m` (world, metres; any
    order, the record lists the image-left one first), and its shape: `sag_m`
    (largest vertical distance between conductor and chord) or, when given,
    `catenary_c_m` = H/w (takes precedence over `sag_m`). `diameter_m`: lab
    thread ~0.001, distribution conductor 0.008-0.020.

    **Appearance:** `polarity` "dark" (wire darker than the sky) or "bright"
    (white thread on a dark lab background); `wire_contrast` in gray levels
    between the wire's own radiance and the median background along it;
    `background` "sky" (gradient + clouds, no ground), "field" (sky, textured
    ground, distant hills: the horizon) or "lab" (wall, floor, table).

    **Clutter:** `n_trees`, `n_buildings` (behind the span, placed so that
    their outlines cross the wire's path), `poles` (pole, crossarm and
    insulators at each end; field/sky only), `n_neighbour_phases` (parallel
    catenaries offset 0.5-1.5 m, similar sag), `neutral_cable` (1-2 m lower,
    slightly different sag), `n_crossing_lines` (other spans further away),
    `n_occluders` (tree crowns in front of parts of the wire, never its ends).

    **End zones:** near a support a real conductor may leave the catenary
    (it runs over a pin insulator, a clamp or a jumper). `end_zone_m` =
    (length at end 1, length at end 2), horizontal metres from each
    attachment point (0: none; end 1 = `end1_m`), and `end_zone_rise_m`: the
    painted wire runs above the catenary there by rise x sin(pi s / length),
    0 at the attachment and at the zone's inner end. The truth (sag, centre
    line) stays the catenary's; `truth["wire_centreline_px"]` is the painted
    wire's.

    **Sensor:** `psf_sigma_px` (Gaussian PSF), `noise_std` (gray levels),
    `jpeg_quality`, `color` (BGR output, else gray).

    **Record:** `click_sigma_px`, `range_sigma_m` (copied to the record).
    """

    camera: dict[str, Any] = field(default_factory=lambda: dict(_DEFAULT_CAMERA))
    position_m: tuple[float, float, float] = (20.0, -40.0, 1.5)
    yaw_deg: float = 90.0
    pitch_deg: float = 8.0
    roll_deg: float = 0.0
    end1_m: tuple[float, float, float] = (0.0, 0.0, 9.0)
    end2_m: tuple[float, float, float] = (40.0, 0.0, 9.0)
    sag_m: float | None = 1.2
    catenary_c_m: float | None = None
    diameter_m: float = 0.012
    polarity: Literal["dark", "bright"] = "dark"
    wire_contrast: float = 60.0
    background: Literal["sky", "field", "lab"] = "field"
    n_trees: int = 3
    n_buildings: int = 2
    poles: bool = True
    n_neighbour_phases: int = 2
    neutral_cable: bool = False
    n_crossing_lines: int = 1
    n_occluders: int = 0
    psf_sigma_px: float = 1.0
    noise_std: float = 2.0
    jpeg_quality: int = 90
    color: bool = True
    click_sigma_px: float = 2.0
    range_sigma_m: float = 0.05
    end_zone_m: tuple[float, float] = (0.0, 0.0)
    end_zone_rise_m: float = 0.0

    def __post_init__(self) -> None:
        cam = _normalise_intrinsics(self.camera)
        object.__setattr__(self, "camera", cam)
        for name in ("position_m", "end1_m", "end2_m"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"SceneSpec.{name} must be 3 finite numbers (metres), got {v}.")
            object.__setattr__(self, name, v)
        if self.catenary_c_m is None and (self.sag_m is None or not self.sag_m > 0):
            raise ValueError("SceneSpec needs sag_m > 0 or catenary_c_m > 0.")
        if self.catenary_c_m is not None and not self.catenary_c_m > 0:
            raise ValueError(f"SceneSpec.catenary_c_m must be > 0, got {self.catenary_c_m}.")
        if not self.diameter_m > 0:
            raise ValueError(f"SceneSpec.diameter_m must be > 0, got {self.diameter_m}.")
        if self.polarity not in ("dark", "bright"):
            raise ValueError(
                f"SceneSpec.polarity must be 'dark' or 'bright', got {self.polarity!r}."
            )
        if self.background not in ("sky", "field", "lab"):
            raise ValueError(
                f"SceneSpec.background must be 'sky', 'field' or 'lab', got {self.background!r}."
            )
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"SceneSpec.jpeg_quality must be 1..100, got {self.jpeg_quality}.")
        e1, e2 = np.array(self.end1_m), np.array(self.end2_m)
        if np.hypot(*(e2 - e1)[:2]) < 1e-6:
            raise ValueError(
                "SceneSpec ends must be horizontally apart (a vertical span has no sag)."
            )
        zones = tuple(float(x) for x in self.end_zone_m)
        if len(zones) != 2 or not all(0.0 <= z for z in zones):
            raise ValueError(
                f"SceneSpec.end_zone_m must be two lengths >= 0 (metres), got {zones}."
            )
        if sum(zones) >= np.hypot(*(e2 - e1)[:2]):
            raise ValueError(
                f"SceneSpec.end_zone_m {zones} leave no span between them: their sum must be "
                "less than the horizontal span."
            )
        object.__setattr__(self, "end_zone_m", zones)


@dataclass(frozen=True, eq=False)
class Scene:
    """A rendered photo: `image` (uint8, (H, W, 3) BGR or (H, W) gray, already
    JPEG-degraded), `jpeg_bytes` (the encoded file, written verbatim by
    `write_scene`), `record` (the crew's measurement record, JSON-ready, exact
    values), `truth` (JSON-ready), the `spec` and the `seed`."""

    image: np.ndarray
    jpeg_bytes: bytes
    record: dict[str, Any]
    truth: dict[str, Any]
    spec: SceneSpec
    seed: int

    def gray(self) -> np.ndarray:
        """The photo as the estimator reads the file: `jpeg_bytes` decoded to
        gray by OpenCV, float32 (H, W). Benchmarks and tests pass this as
        `measure(..., image=)`, so they see what a user's file gives."""
        import cv2  # the renderers need OpenCV anyway; spec itself does not

        buf = np.frombuffer(self.jpeg_bytes, np.uint8)
        return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE).astype(np.float32)


def _normalise_intrinsics(camera: dict[str, Any]) -> dict[str, Any]:
    """Intrinsics dict with float fx, fy, cx, cy, int width/height, 5-term dist."""
    try:
        out = {k: float(camera[k]) for k in ("fx", "fy", "cx", "cy")}
        out["width"], out["height"] = int(camera["width"]), int(camera["height"])
    except KeyError as e:
        raise ValueError(
            f"camera intrinsics need fx, fy, cx, cy, width, height; missing {e}."
        ) from None
    dist = [float(x) for x in camera.get("dist", [0.0] * 5)]
    if len(dist) not in (4, 5):
        raise ValueError(f"camera 'dist' must have 5 (or 4) entries, got {dist}.")
    out["dist"] = dist + [0.0] * (5 - len(dist))
    if out["fx"] <= 0 or out["fy"] <= 0 or out["width"] < 2 or out["height"] < 2:
        raise ValueError(f"camera intrinsics are not physical: {out}.")
    return out


def scale_intrinsics(camera: dict[str, Any], image_scale: float) -> dict[str, Any]:
    """Intrinsics of the same camera with the image resampled by `image_scale`.

    Focal lengths scale by s; a pixel-centre coordinate maps as
    x' = (x + 0.5) * s - 0.5 (OpenCV's pixel-centre origin); the size is
    rounded to the nearest integer (halves up). Distortion is unchanged (it
    acts on normalised coordinates).
    """
    s = float(image_scale)
    if not s > 0:
        raise ValueError(f"image_scale must be > 0, got {image_scale}.")
    c = _normalise_intrinsics(camera)
    return {
        "fx": c["fx"] * s,
        "fy": c["fy"] * s,
        "cx": (c["cx"] + 0.5) * s - 0.5,
        "cy": (c["cy"] + 0.5) * s - 0.5,
        "width": int(math.floor(c["width"] * s + 0.5)),
        "height": int(math.floor(c["height"] * s + 0.5)),
        "dist": list(c["dist"]),
    }


def with_image_scale(spec: SceneSpec, image_scale: float) -> SceneSpec:
    """The same scene seen by the same camera at a different resolution."""
    if image_scale == 1.0:
        return spec
    return dataclasses.replace(spec, camera=scale_intrinsics(spec.camera, image_scale))
