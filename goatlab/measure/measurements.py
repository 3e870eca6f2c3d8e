"""The six body measurements of a goat mesh in the standing rest pose.

The standard livestock conformation measures (the paper's BL, BH, HH, CW, HW, CG), as a technician takes
them with measuring stick and tape on a goat standing square on level ground.

Input: metres, canonical frame (+Z up, +X toward the head, +Y to the goat's left). Output: millimetres.
The ground is the lowest surface point's z unless a ground height is given (a single-view fit should
pass the floor it estimated).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format
from goatlab.measure.girth import ellipse_girth, fit_plane, tape_girth
from goatlab.measure.keypoints import (
    DEFAULT_GIRTH_OFFSET,
    DEFAULT_TOP_RADIUS,
    keypoints_from_landmarks,
    require_points,
)
from goatlab.model.skeleton import MEASUREMENT_KEYPOINT_NAMES, NUM_GIRTH_KEYPOINTS

MEASUREMENTS_FORMAT = "goatlab.measurements/1"
MEASUREMENT_KEYS: tuple[str, ...] = (
    "body_length", "body_height", "hip_height", "chest_width", "hip_width", "chest_girth",
)  # fmt: skip
GIRTH_KEYPOINT_NAMES: tuple[str, ...] = tuple(f"girth_{i:02d}" for i in range(NUM_GIRTH_KEYPOINTS))


@dataclasses.dataclass
class Measurements:
    """The six measurements plus the paper's ellipse girth, all millimetres.

    ``chest_girth`` is the tape's answer (convex hull of the chest's cross-section);
    ``chest_girth_ellipse`` is the paper's (an ellipse fitted to the girth ring keypoints).
    """

    body_length: float
    body_height: float
    hip_height: float
    chest_width: float
    hip_width: float
    chest_girth: float
    chest_girth_ellipse: float

    def as_dict(self) -> dict[str, float]:
        """The six measures by name, in ``MEASUREMENT_KEYS`` order (millimetres; no ellipse girth)."""
        return {k: getattr(self, k) for k in MEASUREMENT_KEYS}

    def to_json_dict(self) -> dict[str, Any]:
        """The ``measurements.json`` content: format tag, units, the six and ``chest_girth_ellipse``."""
        return {"format": MEASUREMENTS_FORMAT, "units": "mm", **dataclasses.asdict(self)}

    @classmethod
    def from_json_dict(cls, data: Mapping[str, Any], source: str = "measurements") -> Measurements:
        """Read :meth:`to_json_dict`'s content back (``chest_girth_ellipse`` optional: NaN if absent).

        Raises:
            GoatlabInputError: naming ``source``, for another format tag or units, or a missing measure.
        """
        data = check_format(data, MEASUREMENTS_FORMAT, source)
        if data.get("units") != "mm":
            raise GoatlabInputError(f"{source}: measurements must be in 'mm', got {data.get('units')!r}")
        missing = [k for k in MEASUREMENT_KEYS if not isinstance(data.get(k), (int, float))]
        if missing:
            raise GoatlabInputError(f"{source}: missing or non-numeric measurements: {', '.join(missing)}")
        return cls(**{k: float(data[k]) for k in MEASUREMENT_KEYS},
                   chest_girth_ellipse=float(data.get("chest_girth_ellipse", np.nan)))  # fmt: skip


def measure_from_keypoints(
    mesh: trimesh.Trimesh, keypoints: Mapping[str, ArrayLike], ground_z: float | None = None
) -> Measurements:
    """The measurements from the measurement keypoints of ``mesh``.

    - body_length: mean over sides of ``|shoulder_point_s - pin_s|``;
    - body_height / hip_height: ``withers_top`` / ``sacrum_top`` z above the ground;
    - hip_width ``|hip_l - hip_r|``, chest_width ``|chest_l - chest_r|``;
    - chest_girth: convex-hull perimeter of the mesh's section with the girth ring's best-fit plane, the
      loop enclosing the ring's centroid (see :func:`goatlab.measure.girth.tape_girth`);
    - chest_girth_ellipse: Ramanujan perimeter of the ellipse fitted to the ring
      (:func:`goatlab.measure.girth.ellipse_girth`).

    Args:
        mesh: the goat surface in the standing rest pose, metres, canonical frame.
        keypoints: name -> (3,) position, metres: every ``MEASUREMENT_KEYPOINT_NAMES`` (from the model's
            ``keypoint_faces`` / ``keypoint_bary``, or :func:`keypoints_from_landmarks`).
        ground_z: the ground height, metres; None for the lowest vertex of ``mesh``.

    Raises:
        GoatlabInputError: a missing keypoint, or a girth plane that finds no chest loop.
    """
    k = require_points(keypoints, MEASUREMENT_KEYPOINT_NAMES, "keypoints")
    ground = float(mesh.vertices[:, 2].min()) if ground_z is None else float(ground_z)
    ring = np.stack([k[n] for n in GIRTH_KEYPOINT_NAMES])
    centroid, normal = fit_plane(ring)
    body_length = np.mean([np.linalg.norm(k[f"shoulder_point_{s}"] - k[f"pin_{s}"]) for s in "lr"])
    metres = {
        "body_length": body_length,
        "body_height": k["withers_top"][2] - ground,
        "hip_height": k["sacrum_top"][2] - ground,
        "chest_width": np.linalg.norm(k["chest_l"] - k["chest_r"]),
        "hip_width": np.linalg.norm(k["hip_l"] - k["hip_r"]),
        "chest_girth": tape_girth(mesh, centroid, normal, inside=centroid),
        "chest_girth_ellipse": ellipse_girth(ring),
    }
    return Measurements(**{name: 1000.0 * float(v) for name, v in metres.items()})


def measure_from_landmarks(
    mesh: trimesh.Trimesh,
    landmarks: Mapping[str, ArrayLike],
    ground_z: float | None = None,
    top_radius: float = DEFAULT_TOP_RADIUS,
    girth_offset: float = DEFAULT_GIRTH_OFFSET,
) -> Measurements:
    """The measurements of a mesh of any topology from its landmarks (name -> (3,), metres).

    :func:`keypoints_from_landmarks` then :func:`measure_from_keypoints`; see those for the arguments.
    """
    return measure_from_keypoints(mesh, keypoints_from_landmarks(mesh, landmarks, top_radius, girth_offset), ground_z)
