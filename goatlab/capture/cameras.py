"""Pinhole depth cameras: intrinsics, extrinsics, projection, and the ``cameras.json`` rig file.

Camera frames follow OpenCV: x right, y down, z forward, metres. A pixel
``(u, v)`` (column, row) has its centre at integer coordinates, so the ray through pixel ``(u, v)`` is
``((u - cx) / fx, (v - cy) / fy, 1)``.

Lens distortion is ignored: the Azure Kinect's NFOV depth lens has a sizeable radial distortion
(k1 0.55, k4 0.89 in a rational model, measured on a real Azure Kinect DK capture), but a synthetic camera
can be an ideal pinhole, and a real frame is undistorted (or its points unprojected by the SDK) before it
reaches goatlab. The intrinsics keep the measured focal lengths and principal point, so image sizes,
fields of view and the hexagonal FOV mask stay those of the real sensor.

Files (``intrinsics.json`` in each RGBD frame folder, ``cameras.json`` in each synthetic dataset frame)::

    intrinsics.json  {"format": "goatlab.intrinsics/1", "width", "height", "fx", "fy", "cx", "cy"}
    cameras.json     {"format": "goatlab.cameras/1",
                      "cameras": [{"name", "intrinsics": {...}, "camera_to_world": 4x4 list}]}
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goatlab import tolerances as tol
from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json, read_json_format

INTRINSICS_FORMAT = "goatlab.intrinsics/1"
CAMERAS_FORMAT = "goatlab.cameras/1"



@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image.

    Attributes:
        width, height: image size, pixels.
        fx, fy: focal lengths, pixels.
        cx, cy: principal point, pixels (pixel centres at integer coordinates).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise GoatlabInputError(f"intrinsics: {key} must be a positive integer, got {value!r}")
            object.__setattr__(self, key, int(value))
        for key in ("fx", "fy", "cx", "cy"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise GoatlabInputError(f"intrinsics: {key} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise GoatlabInputError(f"intrinsics: {key} is {value!r} (must be finite)")
            object.__setattr__(self, key, float(value))
        if self.fx <= 0 or self.fy <= 0:
            raise GoatlabInputError(f"intrinsics: focal lengths must be positive, got fx {self.fx}, fy {self.fy}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of an image."""
        return self.height, self.width

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) float, the camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_json(self) -> dict[str, Any]:
        """The ``goatlab.intrinsics/1`` JSON object."""
        return {"format": INTRINSICS_FORMAT, **dataclasses.asdict(self)}

    @classmethod
    def from_json(cls, data: Any, source: str = "intrinsics") -> Intrinsics:
        """Read a ``goatlab.intrinsics/1`` JSON object.

        Args:
            data: the parsed JSON object.
            source: what to name in error messages (a file, or a camera in a rig file).

        Raises:
            GoatlabInputError: not an object, wrong format tag, missing or bad fields.
        """
        data = check_format(data, INTRINSICS_FORMAT, source)
        keys = [f.name for f in dataclasses.fields(cls)]
        missing = [k for k in keys if k not in data]
        if missing:
            raise GoatlabInputError(f"{source}: intrinsics lack {', '.join(missing)}")
        try:
            return cls(**{k: data[k] for k in keys})
        except GoatlabInputError as e:
            raise GoatlabInputError(f"{source}: {e}") from None

    def pixel_rays(self) -> np.ndarray:
        """Rays through the pixel centres, camera frame, scaled to unit z.

        Returns:
            (H, W, 3) float: ``((u - cx) / fx, (v - cy) / fy, 1)``; a depth ``z`` times the ray is the point.
        """
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points to pixel coordinates.

        Args:
            points_cam: (N, 3) float, camera frame, metres (z > 0 in front of the camera).

        Returns:
            (N, 2) float ``(u, v)``, pixels; NaN for points with z <= 0.
        """
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def unproject(self, depth_m: np.ndarray, pixels: np.ndarray | None = None) -> np.ndarray:
        """Back-project a depth image to camera-frame points: the point of a pixel is its depth times its
        ray (:meth:`pixel_rays`). The one back-projection of fitting, segmentation, calibration and fusion.

        Args:
            depth_m: (H, W) float, depth along the optical axis (z), metres; 0, negative or non-finite = none.
            pixels: optional (H, W) bool, the pixels wanted (e.g. those with a reading).

        Returns:
            (H, W, 3) float, camera frame, metres; NaN where there is no depth. With ``pixels``, (N, 3)
            for its N selected pixels in row-major order (as ``np.nonzero(pixels)`` lists them).
        """
        depth = np.asarray(depth_m, dtype=np.float64)
        if depth.shape != self.shape:
            raise GoatlabInputError(f"depth image is {depth.shape}, intrinsics say {self.shape}")
        rays = _cached_pixel_rays(self)
        if pixels is not None:
            rays, depth = rays[pixels], depth[pixels]
        z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
        return rays * z[..., None]


@functools.lru_cache(maxsize=4)
def _cached_pixel_rays(intrinsics: Intrinsics) -> np.ndarray:
    """:meth:`Intrinsics.pixel_rays`, kept for the next frame of the same camera (read-only)."""
    rays = intrinsics.pixel_rays()
    rays.flags.writeable = False
    return rays


def azure_nfov_unbinned() -> Intrinsics:
    """The Azure Kinect DK depth camera, NFOV unbinned mode (640 x 576), as measured on a real one.

    The measured distortion (k1-k6, p1, p2) is dropped: see the module docstring.
    """
    return Intrinsics(width=640, height=576, fx=504.61, fy=504.73, cx=332.78, cy=348.83)


def read_intrinsics(path: str | os.PathLike) -> Intrinsics:
    """Read an ``intrinsics.json`` file (GoatlabInputError if missing or malformed)."""
    return Intrinsics.from_json(read_json(path), source=str(path))


def write_intrinsics(path: str | os.PathLike, intrinsics: Intrinsics, keep_previous: bool = True) -> Path:
    """Atomically write an ``intrinsics.json`` file."""
    return atomic_write_text(path, json.dumps(intrinsics.to_json(), indent=1) + "\n", keep_previous)


@dataclasses.dataclass(eq=False)
class Camera:
    """A calibrated camera of the rig.

    Attributes:
        name: unique name in the rig (the folder of its views).
        intrinsics: the depth image's intrinsics.
        camera_to_world: (4, 4) float rigid transform taking OpenCV camera coordinates to world
            coordinates (metres); its last column is the camera centre.
    """

    name: str
    intrinsics: Intrinsics
    camera_to_world: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise GoatlabInputError(f"camera name must be a non-empty string, got {self.name!r}")
        self.camera_to_world = _check_rigid(self.camera_to_world, f"camera {self.name!r}")

    @classmethod
    def look_at(
        cls,
        name: str,
        eye: Sequence[float],
        target: Sequence[float],
        up: Sequence[float] = (0.0, 0.0, 1.0),
        intrinsics: Intrinsics | None = None,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target``, with ``up`` pointing up in the image.

        Args:
            name: camera name.
            eye, target: (3,) world points, metres.
            up: (3,) world direction that appears up in the image (image -y); must not be parallel to
                the viewing direction (for a camera looking straight down pick a horizontal one).
            intrinsics: default :func:`azure_nfov_unbinned`.
        """
        eye_, target_, up_ = (np.asarray(a, dtype=np.float64).reshape(3) for a in (eye, target, up))
        forward = target_ - eye_
        if np.linalg.norm(forward) < tol.DEGENERATE:
            raise GoatlabInputError(f"camera {name!r}: eye and target coincide")
        z = forward / np.linalg.norm(forward)
        right = np.cross(z, up_)
        if np.linalg.norm(right) <= tol.DEGENERATE * np.linalg.norm(up_):
            raise GoatlabInputError(f"camera {name!r}: up {up_.tolist()} is parallel to the viewing direction")
        x = right / np.linalg.norm(right)
        y = np.cross(z, x)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([x, y, z], axis=1)
        pose[:3, 3] = eye_
        return cls(name, intrinsics if intrinsics is not None else azure_nfov_unbinned(), pose)

    @property
    def world_to_camera(self) -> np.ndarray:
        """(4, 4) float, the inverse of ``camera_to_world``."""
        rot, t = self.camera_to_world[:3, :3], self.camera_to_world[:3, 3]
        inv = np.eye(4)
        inv[:3, :3] = rot.T
        inv[:3, 3] = -rot.T @ t
        return inv

    @property
    def center(self) -> np.ndarray:
        """(3,) float, the camera centre in the world, metres."""
        return self.camera_to_world[:3, 3].copy()

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points, metres -> (N, 3) camera-frame points."""
        w2c = self.world_to_camera
        return np.asarray(points_world, dtype=np.float64).reshape(-1, 3) @ w2c[:3, :3].T + w2c[:3, 3]

    def to_world(self, points_camera: np.ndarray, directions: bool = False) -> np.ndarray:
        """(N, 3) camera-frame points, metres (unit ``directions``: normals, rotated only) -> (N, 3) world."""
        x = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3) @ self.camera_to_world[:3, :3].T
        return x if directions else x + self.camera_to_world[:3, 3]

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points, metres -> (N, 2) pixel coordinates (NaN behind the camera)."""
        return self.intrinsics.project(self.to_camera(points_world))

    def to_json(self) -> dict[str, Any]:
        """This camera's entry in ``cameras.json``."""
        return {"name": self.name, "intrinsics": self.intrinsics.to_json(),
                "camera_to_world": self.camera_to_world.tolist()}  # fmt: skip

    @classmethod
    def from_json(cls, data: Any, source: str = "camera") -> Camera:
        """Read one ``cameras.json`` entry (GoatlabInputError on bad input)."""
        if not isinstance(data, dict):
            raise GoatlabInputError(f"{source}: a camera must be a JSON object, got {type(data).__name__}")
        missing = [k for k in ("name", "intrinsics", "camera_to_world") if k not in data]
        if missing:
            raise GoatlabInputError(f"{source}: camera lacks {', '.join(missing)}")
        where = f"{source}: camera {data['name']!r}"
        intrinsics = Intrinsics.from_json(data["intrinsics"], source=where)
        try:
            return cls(data["name"], intrinsics, data["camera_to_world"])
        except GoatlabInputError as e:
            raise GoatlabInputError(f"{source}: {e}") from None


def _check_rigid(matrix: Any, what: str) -> np.ndarray:
    """(4, 4) float copy of ``matrix`` after checking it is a finite rigid transform."""
    try:
        m = np.array(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise GoatlabInputError(f"{what}: camera_to_world must be a 4x4 array of numbers") from None
    if m.shape != (4, 4):
        raise GoatlabInputError(f"{what}: camera_to_world must be 4x4, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise GoatlabInputError(f"{what}: camera_to_world has NaN or infinite values")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise GoatlabInputError(f"{what}: camera_to_world's last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    rot = m[:3, :3]
    if np.abs(rot.T @ rot - np.eye(3)).max() > tol.UNIT or np.linalg.det(rot) < 0:
        raise GoatlabInputError(f"{what}: camera_to_world's 3x3 block is not a rotation")
    return m


def write_cameras(path: str | os.PathLike, cameras: Sequence[Camera], keep_previous: bool = True) -> Path:
    """Atomically write a ``cameras.json`` rig file (floats round-trip exactly)."""
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise GoatlabInputError(f"{path}: camera names must be unique, got {names}")
    doc = {"format": CAMERAS_FORMAT, "cameras": [c.to_json() for c in cameras]}
    return atomic_write_text(path, json.dumps(doc, indent=1) + "\n", keep_previous)


def read_cameras(path: str | os.PathLike) -> list[Camera]:
    """Read a ``cameras.json`` rig file.

    Raises:
        GoatlabInputError: missing file, bad JSON, wrong format tag, bad or duplicate cameras.
    """
    p = Path(path)
    return cameras_of(read_json_format(p, CAMERAS_FORMAT), p)


def cameras_of(doc: dict, source: str | os.PathLike) -> list[Camera]:
    """The cameras of a read JSON document's ``cameras`` list (``cameras.json``, a rig file).

    Raises:
        GoatlabInputError: naming ``source``: no list, an empty one, a bad camera, duplicate names.
    """
    entries = doc.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise GoatlabInputError(f"{source}: 'cameras' must be a non-empty list")
    cameras = [Camera.from_json(e, source=str(source)) for e in entries]
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise GoatlabInputError(f"{source}: duplicate camera names in {names}")
    return cameras

