"""Where the camera stood, recovered from the floor and the fit, and what the placement benchmark
says about measuring from there.

One camera sees one side of the goat: how much of the body's width it sees depends on where it is
mounted. ``benchmarks/bench_placement.py`` measured the single-view error per mount a farm can make
(:data:`goatlab.synth.single_view.PLACEMENTS`); :data:`PLACEMENT_MAE_MM` holds its figures, and
:func:`placement_warnings` tells the user when a frame was taken from a mount whose widths or girth
that table gives as poor, and what mount does better.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.capture.ground import GroundPlane

# Single-frame MAE (mm) per placement: benchmarks/bench_placement.py (3 does x standing, walking, cold
# fits, 3-6 fits per placement: side at 2.5 m and oblique from above lost 3 and 2 standing frames to the
# segmentation, which merged the goat with the fence). Re-measure after changing the fit.
PLACEMENT_MAE_MM: dict[str, dict[str, float]] = {
    "side_1.5m": {"chest_width": 12.5, "hip_width": 7.3, "chest_girth": 38.2},
    "side_2.0m": {"chest_width": 13.1, "hip_width": 7.1, "chest_girth": 40.5},
    "side_2.5m": {"chest_width": 12.6, "hip_width": 9.3, "chest_girth": 35.7},
    "oblique_high": {"chest_width": 15.4, "hip_width": 11.3, "chest_girth": 43.9},
    "front_quarter": {"chest_width": 11.9, "hip_width": 7.7, "chest_girth": 36.5},
    "rear_quarter": {"chest_width": 13.7, "hip_width": 7.8, "chest_girth": 41.3},
}
# The recommended mount: side-on at 2 m, about 0.9 m high. No mount made the widths much better seen in
# that table (one camera sees one side; the widths rest on the shape prior from everywhere), and this one
# had the lowest surface error (4.8 mm), every fit good and no frame lost.
RECOMMENDED = "side_2.0m"
POOR_FACTOR = 1.3  # a placement is poor for a measure whose MAE is this much over the recommended one's


@dataclasses.dataclass(frozen=True)
class CameraPose:
    """The camera relative to the floor and the fitted goat (metres, degrees).

    Attributes:
        height_m: the camera's height over the floor.
        down_deg: how far below the horizontal the camera sees the goat's centre.
        distance_m: horizontal distance from the camera to the goat's centre.
        azimuth_deg: the line of sight's angle off square to the goat's body (0: side-on; positive:
            from ahead of the goat, toward its head; +-90: head-on or tail-on).
    """

    height_m: float
    down_deg: float
    distance_m: float
    azimuth_deg: float

    def placement(self) -> str:
        """The nearest of the benchmark's placements (a key of :data:`PLACEMENT_MAE_MM`)."""
        if abs(self.azimuth_deg) >= 30.0:
            return "front_quarter" if self.azimuth_deg > 0 else "rear_quarter"
        if self.down_deg >= 20.0:
            return "oblique_high"
        return min(("side_1.5m", "side_2.0m", "side_2.5m"), key=lambda n: abs(float(n[5:8]) - self.distance_m))


def camera_pose(ground: GroundPlane, posed_vertices: np.ndarray, orient: np.ndarray) -> CameraPose:
    """The camera's pose from a single-view fit's floor and the fitted goat's position and heading, all
    in the camera frame: ``posed_vertices`` (N, 3) float metres, ``orient`` (3,) float the goat's
    rotation (axis-angle, model to camera: a fit's ``params.orient[0]``)."""
    up = ground.normal / np.linalg.norm(ground.normal)
    centre = posed_vertices.mean(axis=0)
    below = float(ground.height(centre))
    sight = centre - (centre @ up) * up  # the line of sight to the centre, projected on the floor
    flat = float(np.linalg.norm(sight))
    rise = float(ground.offset) - below  # how far the camera is above the centre
    head = Rotation.from_rotvec(orient).apply([1.0, 0.0, 0.0])
    head = head - (head @ up) * up
    head /= max(np.linalg.norm(head), tol.DEGENERATE)
    # Side-on, the line of sight is square to the body; seen from ahead of the goat it points back along it.
    azimuth = float(np.degrees(np.arcsin(np.clip(-(sight / max(flat, tol.DEGENERATE)) @ head, -1.0, 1.0))))
    return CameraPose(float(ground.offset), float(np.degrees(np.arctan2(rise, flat))), flat, azimuth)


def placement_warnings(pose: CameraPose) -> list[str]:
    """One line per measure whose single-view error from this placement the benchmark gives as poor
    (over :data:`POOR_FACTOR` times the recommended placement's), with the better mount; none when
    the placement is the recommended one or as good."""
    name = pose.placement()
    here, best = PLACEMENT_MAE_MM[name], PLACEMENT_MAE_MM[RECOMMENDED]
    poor = [k for k in here if here[k] > POOR_FACTOR * best[k]]
    if name == RECOMMENDED or not poor:
        return []
    where = (f"camera {pose.height_m:.1f} m high, {pose.down_deg:.0f} deg down, {pose.distance_m:.1f} m away, "
             f"{pose.azimuth_deg:+.0f} deg off side-on ({name.replace('_', ' ')})")  # fmt: skip
    figures = ", ".join(f"{k.replace('_', ' ')} +-{here[k]:.0f} mm (+-{best[k]:.0f})" for k in poor)
    line = (f"{where}: the placement benchmark gives {figures} from here, against a camera side-on at 2 m, "
            f"0.9 m high (in brackets)")  # fmt: skip
    return [line]


# A rig's cameras that the fit could not use, or a view out of step with the others, make its widths
# and girth those of fewer cameras: said in fit.json's warnings.
OUT_OF_STEP_FACTOR, OUT_OF_STEP_MM = 2.0, 5.0  # a view this far past the best view's chamfer is out of step


def out_of_step(rig: dict) -> list[str]:
    """One line per view of a rig fit (``RGBDFit.rig``) whose own chamfer is over
    :data:`OUT_OF_STEP_FACTOR` times (and :data:`OUT_OF_STEP_MM` more than) the best view's: out of sync
    with the others, or moved since calibration (a fit with such a view is graded poor)."""
    views = rig.get("views") or {}
    if len(views) < 2:
        return []
    best = min(m["chamfer"] for m in views.values())
    return [f"camera {name!r} is {m['chamfer']:.0f} mm off the fit where the best view is {best:.0f} mm: out of "
            f"sync with the others, or moved since calibration"
            for name, m in views.items() if m["chamfer"] > max(OUT_OF_STEP_FACTOR * best, best + OUT_OF_STEP_MM)]


def rig_warnings(rig: dict) -> list[str]:
    """Lines about a rig fit (``RGBDFit.rig``): each camera the fit did without, and why; each view out
    of step with the others (:func:`out_of_step`)."""
    return [f"camera {name!r} not used: {why}" for name, why in rig.get("missing", {}).items()] + out_of_step(rig)
