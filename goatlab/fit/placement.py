"""Where the camera stood, recovered from the floor and the fit, and what the placement benchmark
says about measuring from there.

One camera sees one side of the goat: how much of the body's width it sees depends on where it is
mounted. ``benchmarks/bench_placement.py`` measured the single-view error per mount a farm can make
(:data:`goatlab.synth.single_view.PLACEMENTS`); :data:`PLACEMENT_MAE_MM` holds its figures, and
:func:`placement_warnings` tells the user when a frame was taken from a mount whose widths or girth
that table gives as poor, and what mount does better.

A calibrated rig's set-up (:data:`RIG_SETUPS`: one side camera, side + overhead, side + oblique, two
sides, front + rear quarter, the eight-camera corridor) is recognised from its cameras' poses about the
fitted goat (:func:`rig_camera_poses`, :func:`recognise_setup`); :data:`RIG_MAE_MM` holds the
benchmark's figures per set-up, and :func:`rig_warnings` says when a rig's set-up is poor for a measure
and which two-camera set-up does better.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.capture.cameras import Camera
from goatlab.capture.ground import GroundPlane

# Single-frame MAE (mm) per placement: benchmarks/bench_placement.py (3 does x standing, walking, cold
# fits, 4-6 fits per placement: side at 2.5 m lost 2 standing frames and oblique from above 2 walking
# frames to the segmentation, which merged the goat with the fence or saw too little of her).
# Re-measure after changing the fit.
PLACEMENT_MAE_MM: dict[str, dict[str, float]] = {
    "side_1.5m": {"chest_width": 7.2, "hip_width": 5.5, "chest_girth": 17.1},
    "side_2.0m": {"chest_width": 10.5, "hip_width": 5.2, "chest_girth": 20.9},
    "side_2.5m": {"chest_width": 9.9, "hip_width": 9.9, "chest_girth": 23.2},
    "oblique_high": {"chest_width": 15.7, "hip_width": 19.0, "chest_girth": 73.1},
    "front_quarter": {"chest_width": 9.3, "hip_width": 6.5, "chest_girth": 24.5},
    "rear_quarter": {"chest_width": 13.0, "hip_width": 3.8, "chest_girth": 32.9},
}
# The recommended mount: side-on at 2 m, about 0.9 m high. No mount made the widths much better seen in
# that table (one camera sees one side; the widths rest on the shape prior from everywhere); this one had
# every fit good, no frame lost, and a surface error (4.5 mm) within 0.3 mm of the 1.5 m mount's (whose
# widths were 2-3 mm better here: 6 fits a mount, within the table's sampling noise).
RECOMMENDED = "side_2.0m"
POOR_FACTOR = 1.3  # a placement is poor for a measure whose MAE is this much over the recommended one's
# ... and a rig set-up, this much more too: six fits a set-up leave a few mm of sampling noise in an MAE
# (a 1.4 against 1.1 mm width, or 7.5 against 3.5 mm of girth, is no warning).
POOR_MARGIN_MM = 5.0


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
    figures = poor_figures(PLACEMENT_MAE_MM[name], PLACEMENT_MAE_MM[RECOMMENDED])
    if name == RECOMMENDED or figures is None:
        return []
    where = (f"camera {pose.height_m:.1f} m high, {pose.down_deg:.0f} deg down, {pose.distance_m:.1f} m away, "
             f"{pose.azimuth_deg:+.0f} deg off side-on ({name.replace('_', ' ')})")  # fmt: skip
    line = (f"{where}: the placement benchmark gives {figures} from here, against a camera side-on at 2 m, "
            f"0.9 m high (in brackets)")  # fmt: skip
    return [line]


def poor_figures(here: dict[str, float], best: dict[str, float], margin_mm: float = 0.0) -> str | None:
    """The measures of ``here`` (measure -> MAE, mm) over :data:`POOR_FACTOR` times, and ``margin_mm``
    more than, ``best``'s, as ``"chest width +-16 mm (+-11), ..."``; None when there are none."""
    poor = [k for k in here if here[k] > max(POOR_FACTOR * best[k], best[k] + margin_mm)]
    if not poor:
        return None
    return ", ".join(f"{k.replace('_', ' ')} +-{here[k]:.0f} mm (+-{best[k]:.0f})" for k in poor)


# Set-up -> its cameras: a placement of goatlab.synth.single_view.PLACEMENTS ("~" before it: on the
# other side of the corridor from the first camera), "overhead", or "corridor" (the eight-camera lab rig).
RIG_SETUPS: dict[str, tuple[str, ...]] = {
    "side": ("side_2.0m",),
    "side+overhead": ("side_2.0m", "overhead"),
    "side+oblique": ("side_2.0m", "oblique_high"),
    "two_sides": ("side_2.0m", "~side_2.0m"),
    "front+rear_quarter": ("front_quarter", "~rear_quarter"),
    "corridor": ("corridor",),
}
CORRIDOR_MIN_CAMERAS = 5  # a rig of this many cameras or more around the goat is taken for the corridor
OVERHEAD_DOWN_DEG = 60.0  # a camera seeing the goat's centre this far below the horizontal is overhead
OBLIQUE_DOWN_DEG, QUARTER_AZIMUTH_DEG = 20.0, 30.0  # as CameraPose.placement tells them apart

# Single-frame MAE (mm) per rig set-up, in family: benchmarks/bench_placement.py (the wide space's
# training populations, 3 does x standing, walking, cold fits, 6 a set-up, none refused; a one-camera
# rig is "side"). Re-measure after changing the fit.
RIG_MAE_MM: dict[str, dict[str, float]] = {
    "side": {"chest_width": 19.9, "hip_width": 18.6, "chest_girth": 48.6},
    "side+overhead": {"chest_width": 2.2, "hip_width": 6.0, "chest_girth": 5.1},
    "side+oblique": {"chest_width": 14.1, "hip_width": 14.8, "chest_girth": 37.0},
    "two_sides": {"chest_width": 1.7, "hip_width": 10.6, "chest_girth": 3.1},
    "front+rear_quarter": {"chest_width": 1.4, "hip_width": 10.4, "chest_girth": 4.3},
    "corridor": {"chest_width": 1.4, "hip_width": 8.8, "chest_girth": 2.9},
}
# The set-up the warnings name: two side cameras facing each other, the two-camera set-up with the
# lowest widths' and girth's MAE over both of the benchmark's rows (in family and held-out body plans:
# side + overhead was as good in family, but its girth was 31 mm off on the held-out body plans, two
# sides' 7 mm).
RIG_RECOMMENDED = "two_sides"


@dataclasses.dataclass(frozen=True)
class RigCameraPose:
    """One rig camera's pose about the fitted goat (:class:`CameraPose`), the side it stands on and
    its role (``side``, ``oblique_high``, ``front_quarter``, ``rear_quarter``, ``overhead``)."""

    name: str
    pose: CameraPose
    left: bool  # on the goat's left (+Y of the model: her left when she faces +X)

    @property
    def role(self) -> str:
        """Overhead from :data:`OVERHEAD_DOWN_DEG` down, else the nearest single-view placement (the side ones as ``side``)."""
        if self.pose.down_deg >= OVERHEAD_DOWN_DEG:
            return "overhead"
        name = self.pose.placement()
        return "side" if name.startswith("side") else name

    def summary(self) -> dict:
        """``fit.json``'s ``rig["poses"][name]``: the pose (m, degrees), side and role."""
        return {**dataclasses.asdict(self.pose), "left": self.left, "role": self.role}


def rig_camera_poses(cameras: list[Camera], posed_vertices: np.ndarray, orient: np.ndarray) -> list[RigCameraPose]:
    """Each camera's pose about a rig fit's goat: ``posed_vertices`` (N, 3) float metres and ``orient``
    (3,) float her rotation (axis-angle, model to world), both in the rig's world (floor z = 0, +Z up)."""
    centre = posed_vertices.mean(axis=0)
    to_world = Rotation.from_rotvec(orient)
    left_dir = to_world.apply([0.0, 1.0, 0.0])
    out = []
    for cam in cameras:
        w2c = cam.world_to_camera
        in_cam = posed_vertices @ w2c[:3, :3].T + w2c[:3, 3]
        orient_cam = (Rotation.from_matrix(w2c[:3, :3]) * to_world).as_rotvec()
        pose = camera_pose(GroundPlane.from_camera_pose(cam.camera_to_world), in_cam, orient_cam)
        out.append(RigCameraPose(cam.name, pose, bool((cam.center - centre)[:2] @ left_dir[:2] > 0)))
    return out


def _spec_role(spec: str) -> str:
    name = spec.lstrip("~")
    return "side" if name.startswith("side") else name


def recognise_setup(poses: list[RigCameraPose]) -> str | None:
    """The set-up of :data:`RIG_SETUPS` a rig's cameras make (:func:`rig_camera_poses`): the corridor
    for :data:`CORRIDOR_MIN_CAMERAS` or more; otherwise the set-up with as many cameras whose roles
    match theirs, on the same or opposite sides as it puts them (an overhead camera on either); None
    when none matches (another rig: no set-up warnings, the single view's model error in the std)."""
    if len(poses) >= CORRIDOR_MIN_CAMERAS:
        return "corridor"
    for setup, specs in RIG_SETUPS.items():
        if specs == ("corridor",) or len(specs) != len(poses):
            continue
        for first in poses:  # every camera as the set-up's first (its others: one more at most)
            ordered = [first, *(p for p in poses if p is not first)]
            if all(p.role == _spec_role(s) and (p.role == "overhead" or (p.left == first.left) != s.startswith("~"))
                   for p, s in zip(ordered, specs)):  # fmt: skip
                return setup
    return None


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
    of step with the others (:func:`out_of_step`); and the set-up's (``rig["setup"]``,
    :func:`recognise_setup`) measures that :data:`RIG_MAE_MM` gives as poor (:func:`setup_warnings`)."""
    return ([f"camera {name!r} not used: {why}" for name, why in rig.get("missing", {}).items()] + out_of_step(rig)
            + setup_warnings(rig.get("setup")))


def setup_warnings(setup: str | None) -> list[str]:
    """One line when :data:`RIG_MAE_MM` gives ``setup`` as poor for a width or the girth: over
    :data:`POOR_FACTOR` times, and :data:`POOR_MARGIN_MM` more than, :data:`RIG_RECOMMENDED`'s MAE;
    none for the recommended set-up, one as good, or a set-up the table does not hold (None: not recognised)."""
    if setup is None or setup == RIG_RECOMMENDED or setup not in RIG_MAE_MM:
        return []
    figures = poor_figures(RIG_MAE_MM[setup], RIG_MAE_MM[RIG_RECOMMENDED], POOR_MARGIN_MM)
    if figures is None:
        return []
    return [f"rig set-up {setup}: the placement benchmark gives {figures} from it, against "
            f"{RIG_RECOMMENDED.replace('_', ' ')} (in brackets)"]  # fmt: skip
