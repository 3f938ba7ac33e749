"""Synthetic photos of a hanging conductor with exact truth.

Used by tests, benchmarks and bundled samples to check accuracy claims. The
physics is written here independently of the package's own curve model (no
import of `sagjax._geometry`): the conductor is a true catenary in the vertical
plane through its two attachment points, projected with OpenCV's
`cv2.projectPoints` (full 5-term distortion), rendered as a partial-coverage
profile of its physical width, then blurred (PSF), noised and JPEG-compressed.

Frames and conventions:
- world frame: X east, Y north, Z up, metres; the ground is Z = 0.
- camera pose: `position_m`; `yaw_deg` = azimuth of the optical axis measured
  counter-clockwise from world +X (yaw 90 looks north); `pitch_deg` > 0 looks
  up; `roll_deg` turns the camera about its optical axis. The levelling the
  phone's accelerometer reports follows from gravity in the OpenCV camera frame,
  g_cam = (sin r cos p, cos r cos p, -sin p): pitch = asin(-g_cam[2]),
  roll = atan2(g_cam[0], g_cam[1]); with this module's pose convention those are
  exactly `pitch_deg` and `roll_deg`.
- pixels: OpenCV (x = column, y = row, origin at the centre of the top-left
  pixel).

Modules, in the order of the data flow:
- `spec`: `SceneSpec`, `Scene`, intrinsics scaling;
- `truth`: `Catenary`, `catenary_from_sag`, camera pose and projection, the
  projected centreline (shared by every family: the physics is one);
- `layout`: the first family's clutter geometry (poles, phases, neutral,
  crossing lines, trees, buildings);
- `background`: the first family's procedural textures and backgrounds;
- `renderer`: the first family's renderer (`render`, Gaussian PSF, sensor) and
  `write_scene`;
- `paper`: the paper's Tables 1-3 (`paper_table_views`, `PAPER_CAMERA`);
- `random_scenes`: the first family's broad set (`random_scene_spec`,
  `broad_set`);
- `family2`: a second scene family whose appearance differs on purpose
  (`family2_spec`, `family2_set`, `render_family2`), with its layout
  (`family2_layout`), optics and sensor (`family2_optics`) and procedural
  scenery (`family2_scenery`);
- `support`: `supportability`, whether the truth says a photo can support an
  answer at all (computed from the truth and the render, never the estimator).

Public API: `SceneSpec`, `Scene`, `render`, `write_scene`, `Catenary`,
`catenary_from_sag`, `PaperView`, `paper_table_views`, `paper_field_span_m`,
`random_scene_spec`, `broad_set`, `scale_intrinsics`, `with_image_scale`,
`PAPER_CAMERA`, `Family2Spec`, `family2_spec`, `family2_set`,
`render_family2`, `supportability`.
"""

from __future__ import annotations

from . import background, layout, paper, random_scenes, renderer, spec, truth
from .family2 import Family2Spec as Family2Spec
from .family2 import family2_set as family2_set
from .family2 import family2_spec as family2_spec
from .family2 import render_family2 as render_family2
from .paper import PAPER_CAMERA as PAPER_CAMERA
from .paper import PaperView as PaperView
from .paper import _ends_margin_px as _ends_margin_px
from .paper import paper_field_span_m as paper_field_span_m
from .paper import paper_table_views as paper_table_views
from .random_scenes import _scene_ok as _scene_ok
from .random_scenes import broad_set as broad_set
from .random_scenes import random_scene_spec as random_scene_spec
from .renderer import render as render
from .renderer import write_scene as write_scene
from .spec import Scene as Scene
from .spec import SceneSpec as SceneSpec
from .spec import scale_intrinsics as scale_intrinsics
from .spec import with_image_scale as with_image_scale
from .support import supportability as supportability
from .truth import Catenary as Catenary
from .truth import _levelling_deg as _levelling_deg
from .truth import _make_cam as _make_cam
from .truth import _rotation_world_to_cam as _rotation_world_to_cam
from .truth import catenary_from_sag as catenary_from_sag

__all__ = [
    "PAPER_CAMERA",
    "Catenary",
    "Family2Spec",
    "PaperView",
    "Scene",
    "SceneSpec",
    "broad_set",
    "catenary_from_sag",
    "family2_set",
    "family2_spec",
    "paper_field_span_m",
    "paper_table_views",
    "random_scene_spec",
    "render",
    "render_family2",
    "scale_intrinsics",
    "supportability",
    "with_image_scale",
    "write_scene",
]

# `synth` was one module until the split; code written against it may use one
# of its private helpers as `synth._name`. Those resolve here, from whichever
# submodule now holds them (the names above are the ones in use today).
_OLD_HOMES = (truth, spec, layout, background, renderer, paper, random_scenes)


def __getattr__(name: str):
    if name.startswith("_") and not name.startswith("__"):
        for mod in _OLD_HOMES:
            if name in vars(mod):
                return vars(mod)[name]
    raise AttributeError(f"module 'sagjax.synth' has no attribute {name!r}")
