"""Body measurements of a goat mesh in the standing rest pose: BL, BH, HH, CW, HW and chest girth.

Meshes in metres, canonical frame (+Z up, +X toward the head, +Y to the goat's left); results in mm.

- :mod:`goatlab.measure.girth`: the girth plane's cross-section, its convex-hull perimeter (the tape),
  and the paper's ellipse fit with Ramanujan's perimeter;
- :mod:`goatlab.measure.keypoints`: measurement keypoints from the 32 landmarks on any topology;
- :mod:`goatlab.measure.measurements`: the measurements from the keypoints.
"""

from goatlab.measure.girth import (
    PlaneFrame,
    chest_loop,
    ellipse_girth,
    ellipse_perimeter,
    fit_ellipse,
    fit_plane,
    girth_section,
    hull_perimeter,
    plane_frame,
    tape_girth,
)
from goatlab.measure.keypoints import (
    DEFAULT_GIRTH_OFFSET,
    DEFAULT_TOP_RADIUS,
    REQUIRED_LANDMARKS,
    body_axis,
    girth_ring,
    highest_point_near,
    keypoints_from_landmarks,
)
from goatlab.measure.measurements import (
    MEASUREMENT_KEYS,
    MEASUREMENTS_FORMAT,
    Measurements,
    measure_from_keypoints,
    measure_from_landmarks,
)

__all__ = [
    "DEFAULT_GIRTH_OFFSET",
    "DEFAULT_TOP_RADIUS",
    "MEASUREMENTS_FORMAT",
    "MEASUREMENT_KEYS",
    "REQUIRED_LANDMARKS",
    "Measurements",
    "PlaneFrame",
    "body_axis",
    "chest_loop",
    "ellipse_girth",
    "ellipse_perimeter",
    "fit_ellipse",
    "fit_plane",
    "girth_ring",
    "girth_section",
    "highest_point_near",
    "hull_perimeter",
    "keypoints_from_landmarks",
    "measure_from_keypoints",
    "measure_from_landmarks",
    "plane_frame",
    "tape_girth",
]
