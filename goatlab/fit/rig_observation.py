"""One synchronised capture of several calibrated cameras prepared for one fit (world frame, metres).

A :class:`RigFrame` holds each camera's RGBD frame of one moment with the rig's cameras
(:class:`goatlab.capture.cameras.Camera`: intrinsics and camera-to-world pose; the world's floor at
z = 0, +Z up, as ``goatlab calibrate`` writes it). :func:`observe_rig` finds the goat in every view
(:func:`goatlab.fit.observation.observe`, each view its own mask, outline and visibility) and gathers
them in a :class:`RigObservation`: the views in their camera frames, the goat's points and normals
of all of them in the world, and the floor from the rig (not from any one view). A fit of it
(:class:`goatlab.fit.rgbd.FrameFitter`) lives in the world frame; each view's terms look at the model
through its camera (:mod:`goatlab.fit.frame_terms`).

What a view cannot give is left out and said: a camera without a frame at that moment (dropped, out of
sync), one where the goat is not in view or shows too few pixels. What would misalign the fit is
refused (:class:`RigMismatch`): a frame whose intrinsics are not its camera's, a camera whose own
floor is not where the rig puts it (moved since calibration, or another rig's file).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from goatlab.capture.cameras import Camera
from goatlab.capture.frames import RGBDFrame
from goatlab.capture.ground import GroundPlane
from goatlab.capture.rig_frames import RigFrame, RigMismatch
from goatlab.capture.segment import SourceFault
from goatlab.fit.observation import Observation, observe, observe_tracked
from goatlab.io.errors import GoatlabInputError

if TYPE_CHECKING:
    from goatlab.fit.keypoints2d import Keypoints2D
    from goatlab.fit.result import RGBDFit

# A view's own floor (segmentation's plane fit) may lie this far from the rig's, at the goat's distance,
# before the rig is refused: the plane fit is good to about a centimetre at 2.5 m (sensor_stats.md); a
# camera knocked by a few degrees puts the floor 5-10 cm off there.
FLOOR_TOLERANCE_M = 0.04
FLOOR_TOLERANCE_DEG = 2.5


@dataclasses.dataclass(eq=False)
class CameraView:
    """One camera's view of a capture: its observation (camera frame) and the rig's camera."""

    name: str
    obs: Observation
    camera: Camera

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) float, world -> this camera's frame."""
        return self.camera.world_to_camera[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        """(3,) float, metres: ``x_cam = rotation @ x_world + translation``."""
        return self.camera.world_to_camera[:3, 3]


def world_floor() -> GroundPlane:
    """The rig's floor in its world frame: z = 0, +Z up."""
    return GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0, 0.0)


def camera_floor(camera: Camera) -> GroundPlane:
    """The rig's floor in ``camera``'s frame: height(x_cam) = z of the point in the world."""
    return GroundPlane.from_camera_pose(camera.camera_to_world)


@dataclasses.dataclass(eq=False)
class RigObservation:
    """A capture of several cameras prepared for one fit (world frame, metres).

    Duck-types what a fit's start reads of a single view's :class:`Observation` (``points``,
    ``normals``, ``ground``, ``keypoints``), in the world.

    Attributes:
        views: the views the fit uses, in the rig's camera order.
        ground: the rig's floor (:func:`world_floor`).
        points: (P, 3) float, every view's goat points in the world.
        normals: (P, 3) float, their unit normals.
        eye: (3,) the centre of the camera that sees most of the goat (a cold fit's placement puts the
            body behind the surface it sees).
        missing: camera name -> why the fit does without it.
    """

    views: list[CameraView]
    ground: GroundPlane
    points: np.ndarray
    normals: np.ndarray
    eye: np.ndarray
    missing: dict[str, str]
    keypoints: None = None

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.views]

    def centroids(self) -> dict[str, np.ndarray]:
        """Camera name -> the mean (3,) of its view's goat points in the world: a tracking step's
        start moves by how far each camera's own centroid moved (a camera dropping out or coming back
        shifts the centroid of all the points without the goat moving)."""
        return {v.name: v.camera.to_world(v.obs.points.mean(axis=0))[0] for v in self.views}


def rig_observation(views: list[CameraView], missing: dict[str, str]) -> RigObservation:
    """Gather views into a :class:`RigObservation` (the floor from the rig).

    Raises:
        GoatlabInputError: no view could be used (each camera's reason named).
    """
    if not views:
        why = "; ".join(f"{n}: {r}" for n, r in missing.items()) or "no camera gave a frame"
        raise GoatlabInputError(f"no camera shows the goat ({why})")
    points = np.concatenate([v.camera.to_world(v.obs.points) for v in views])
    normals = np.concatenate([v.camera.to_world(v.obs.normals, directions=True) for v in views])
    best = max(views, key=lambda v: len(v.obs.points))
    return RigObservation(views, world_floor(), points, normals, best.camera.center, dict(missing))


def check_floor(name: str, own: GroundPlane, camera: Camera, points: np.ndarray) -> None:
    """Refuse a view whose own floor ``own`` (camera frame) is not the rig's floor for ``camera``:
    more than :data:`FLOOR_TOLERANCE_DEG` apart in tilt, or more than :data:`FLOOR_TOLERANCE_M` apart
    in height at the goat's points ``points`` (P, 3, camera frame).

    Raises:
        RigMismatch: naming the camera, by how much, and the likely causes.
    """
    rig = camera_floor(camera)
    angle = float(np.degrees(np.arccos(np.clip(own.normal @ rig.normal, -1.0, 1.0))))
    at = points.mean(axis=0) if len(points) else np.zeros(3)
    gap = abs(float(own.height(at) - rig.height(at)))
    if angle > FLOOR_TOLERANCE_DEG or gap > FLOOR_TOLERANCE_M:
        raise RigMismatch(f"camera {name!r}: the floor it sees is {angle:.1f} degrees and {100 * gap:.0f} cm off "
                          f"where the rig puts it (the camera moved since calibration, or the rig file is "
                          f"another rig's): calibrate again")  # fmt: skip


def observe_rig(frame: RigFrame) -> RigObservation:
    """Find the goat in every camera's frame (:func:`goatlab.fit.observation.observe`) and gather the
    views; a camera where the goat is not in view, or shows too few pixels, is left out with its
    reason (:attr:`RigObservation.missing`).

    Raises:
        RigMismatch: a camera's floor is not where the rig puts it (:func:`check_floor`).
        SourceFault: a frame the sensor garbled (as :func:`observe`).
        GoatlabInputError: no camera shows the goat.
    """
    views, missing = [], dict(frame.missing)
    for name, camera in frame.cameras.items():
        if name not in frame.frames:
            missing.setdefault(name, "no frame")
            continue
        try:
            obs = observe(frame.frames[name])
        except SourceFault:  # a RigMismatch too
            raise
        except GoatlabInputError as e:
            missing[name] = str(e)
            continue
        check_floor(name, obs.ground, camera, obs.points)
        obs.ground = camera_floor(camera)  # the rig's, as the fit uses it
        views.append(CameraView(name, obs, camera))
    return rig_observation(views, missing)


def observe_rig_tracked(frame: RigFrame, last: RGBDFit) -> RigObservation:
    """The goat of every camera's frame found near the last fit (world frame: its posed vertices taken
    into each camera, :func:`goatlab.fit.observation.observe_tracked` with the rig's floor there); a
    camera that lost the goat is left out.

    Raises:
        GoatlabInputError: no camera found the goat near the last fit (the caller looks in the whole frames).
    """
    views, missing = [], dict(frame.missing)
    for name, camera in frame.cameras.items():
        if name not in frame.frames:
            missing.setdefault(name, "no frame")
            continue
        w2c = camera.world_to_camera
        near = dataclasses.replace(last, posed_vertices=last.posed_vertices @ w2c[:3, :3].T + w2c[:3, 3],
                                   ground=camera_floor(camera))  # fmt: skip
        try:
            obs = observe_tracked(frame.frames[name], near)
        except SourceFault:
            raise
        except GoatlabInputError as e:
            missing[name] = str(e)
            continue
        views.append(CameraView(name, obs, camera))
    return rig_observation(views, missing)


AnyObservation = Observation | RigObservation  # what a fit takes: one camera's frame, or a rig's capture


def observe_frame(frame: RGBDFrame | RigFrame, keypoints: Keypoints2D | None = None) -> AnyObservation:
    """A single camera's frame by :func:`goatlab.fit.observation.observe`, a rig's by :func:`observe_rig`
    (keypoints: a single view's only)."""
    return observe_rig(frame) if isinstance(frame, RigFrame) else observe(frame, keypoints)


def observe_near(frame: RGBDFrame | RigFrame, last: RGBDFit, keypoints: Keypoints2D | None = None) -> AnyObservation:
    """The goat found near the last fit: :func:`goatlab.fit.observation.observe_tracked`, or
    :func:`observe_rig_tracked` for a rig's capture."""
    return observe_rig_tracked(frame, last) if isinstance(frame, RigFrame) else observe_tracked(frame, last, keypoints)
