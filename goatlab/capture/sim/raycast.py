"""Ray-cast rendering of a scene from a camera: clean depth, normals, object ids and a shaded colour.

One ray per pixel centre (:meth:`Intrinsics.pixel_rays`), first hit by Embree (embreex, the library
behind trimesh's ``ray_pyembree``, called directly: float32, vertices centred on the scene for
precision); the hit distance and barycentric coordinates are then recomputed in
float64 (Moller-Trumbore on the hit triangle), so a rendered plane is exact to ~1e-12 m and the only
depth noise is the sensor model's (:mod:`goatlab.capture.sim.sensor`).

Colour is registered to the depth image (same camera, same size), as in an RGBD frame folder:
Lambertian shading of the albedo under a fixed barn light from above plus an ambient term.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from goatlab import tolerances as tol
from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.sim.scene import NO_OBJECT, Scene

LIGHT_DIRECTION = (0.3, -0.2, 1.0)  # world direction toward the (distant) light, normalised on use
AMBIENT = 0.35  # fraction of the albedo seen in full shadow


@dataclasses.dataclass(eq=False)
class RenderedView:
    """A noiseless render at the depth camera's resolution.

    Attributes:
        camera: the camera it was rendered from.
        depth: (H, W) float, metres along the optical axis (camera z, not ray length); inf where no hit.
        normals: (H, W, 3) float, world frame, unit, turned to face the camera; 0 where no hit.
        object_id: (H, W) int32 object id of the surface hit; 0 where no hit.
        cos_incidence: (H, W) float in [0, 1], cosine of the angle between the ray and the surface
            normal (1 = frontal); 0 where no hit.
        color: (H, W, 3) uint8 RGB, shaded, registered to ``depth``; the scene's background where no hit.
        ir_reflectivity: (H, W) float, the hit object's near-IR reflectivity (rho); 0 where no hit.
    """

    camera: Camera
    depth: np.ndarray
    normals: np.ndarray
    object_id: np.ndarray
    cos_incidence: np.ndarray
    color: np.ndarray
    ir_reflectivity: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(H, W) bool, pixels whose ray hit a surface."""
        return self.object_id != NO_OBJECT


class Raycaster:
    """A scene prepared for ray casting (one Embree BVH over all its objects); render many views.

    Args:
        scene: the meshes; they are copied into one buffer, so later edits to them are not seen.
    """

    def __init__(self, scene: Scene) -> None:
        if not scene.objects:
            raise ValueError("cannot ray-cast an empty scene")
        self.scene = scene
        offsets = np.cumsum([0] + [len(o.mesh.vertices) for o in scene.objects])
        vertices = np.concatenate([np.asarray(o.mesh.vertices, dtype=np.float64) for o in scene.objects])
        faces = np.concatenate(
            [np.asarray(o.mesh.faces, dtype=np.int64) + off for o, off in zip(scene.objects, offsets)]
        )
        self._face_object = np.concatenate([np.full(len(o.mesh.faces), i) for i, o in enumerate(scene.objects)])
        self._object_ids = np.array([o.object_id for o in scene.objects], dtype=np.int32)
        self._object_ir = np.array([o.ir_reflectivity for o in scene.objects], dtype=np.float64)
        self._face_smooth = np.array([o.smooth for o in scene.objects])[self._face_object]
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        tris = mesh.triangles  # (F, 3, 3)
        # Corner 0 and the two edges from it, coordinate-major (3, F): fast row-wise products after a gather.
        corner_edges = (tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        self._v0, self._e1, self._e2 = (np.ascontiguousarray(a.T) for a in corner_edges)
        self._faces = faces
        self._face_normals = mesh.face_normals
        self._vertex_normals = np.concatenate(
            [o.mesh.vertex_normals if o.smooth else np.zeros((len(o.mesh.vertices), 3)) for o in scene.objects]
        )
        self._vertex_albedo = np.concatenate([o.vertex_albedo() for o in scene.objects]).astype(np.float32)
        self._background = np.round(255.0 * np.clip(scene.background_rgb, 0.0, 1.0)).astype(np.uint8)
        self._light = np.asarray(LIGHT_DIRECTION, dtype=np.float64) / np.linalg.norm(LIGHT_DIRECTION)
        self._centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._embree = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self._embree, vertices=(vertices - self._centre).astype(np.float32),
                     indices=faces.astype(np.int32))  # fmt: skip
        self._rays: dict[Intrinsics, np.ndarray] = {}

    def render(self, camera: Camera) -> RenderedView:
        """Render the scene from ``camera`` (see :class:`RenderedView`)."""
        intr = camera.intrinsics
        h, w = intr.shape
        if intr not in self._rays:
            self._rays[intr] = intr.pixel_rays().reshape(-1, 3)
        rot, origin = camera.camera_to_world[:3, :3], camera.camera_to_world[:3, 3]
        # World directions scaled so the camera-z component is 1: the hit parameter t is then the depth.
        dirs = self._rays[intr] @ rot.T
        origins = np.broadcast_to((origin - self._centre).astype(np.float32), dirs.shape)
        tri = self._embree.run(np.ascontiguousarray(origins), dirs.astype(np.float32))
        ray = np.flatnonzero(tri >= 0)
        tri = tri[ray]
        d = np.ascontiguousarray(dirs[ray].T)  # (3, M)
        t, bu, bv = _moller_trumbore(origin, d, *(np.take(a, tri, axis=1) for a in (self._v0, self._e1, self._e2)))
        good = np.flatnonzero(np.isfinite(t) & (t > 0))
        ray, tri, t, bu, bv = ray[good], tri[good], t[good], bu[good], bv[good]
        d = d[:, good].T
        bary = np.stack([1.0 - bu - bv, bu, bv], axis=1).clip(0.0, 1.0)
        bary /= bary.sum(axis=1, keepdims=True)
        corners = np.take(self._faces, tri, axis=0)  # (M, 3) vertex ids

        unit_d = d / np.linalg.norm(d, axis=1, keepdims=True)
        face_n = np.take(self._face_normals, tri, axis=0)
        n = face_n.copy()
        smooth = np.flatnonzero(self._face_smooth[tri])
        smooth_n = np.einsum("mk,mkc->mc", bary[smooth], self._vertex_normals[corners[smooth]])
        n[smooth] = smooth_n / np.maximum(np.linalg.norm(smooth_n, axis=1, keepdims=True), tol.ZERO)
        # Face the camera; the face normal decides the side (an interpolated normal may tip over at silhouettes).
        n *= -np.sign(_dot(face_n, unit_d))[:, None]
        cos_inc = np.clip(-_dot(n, unit_d), 0.0, 1.0)

        obj = self._face_object[tri]
        b32 = bary.astype(np.float32)
        albedo = sum(b32[:, k, None] * np.take(self._vertex_albedo, corners[:, k], axis=0) for k in range(3))
        shade = (AMBIENT + (1.0 - AMBIENT) * np.clip(n @ self._light, 0.0, None)).astype(np.float32)

        depth = np.full(h * w, np.inf)
        depth[ray] = t
        normals = np.zeros((h * w, 3))
        normals[ray] = n
        object_id = np.full(h * w, NO_OBJECT, dtype=np.int32)
        object_id[ray] = self._object_ids[obj]
        cos_incidence = np.zeros(h * w)
        cos_incidence[ray] = cos_inc
        color = np.empty((h * w, 3), dtype=np.uint8)
        color[:] = self._background
        color[ray] = np.round(np.float32(255.0) * np.clip(albedo * shade[:, None], 0.0, 1.0))
        ir = np.zeros(h * w)
        ir[ray] = self._object_ir[obj]
        return RenderedView(
            camera=camera,
            depth=depth.reshape(h, w),
            normals=normals.reshape(h, w, 3),
            object_id=object_id.reshape(h, w),
            cos_incidence=cos_incidence.reshape(h, w),
            color=color.reshape(h, w, 3),
            ir_reflectivity=ir.reshape(h, w),
        )


def render_view(scene: Scene, camera: Camera) -> RenderedView:
    """Render one view (builds a :class:`Raycaster`; keep one to render several views of a scene)."""
    return Raycaster(scene).render(camera)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of two (M, 3) arrays."""
    return np.einsum("mc,mc->m", a, b)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot products of two (3, M) arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross products of two (3, M) arrays."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _moller_trumbore(
    origin: np.ndarray, dirs: np.ndarray, v0: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-plane parameters and barycentrics of rays on their (already known) hit triangles.

    Args:
        origin: (3,) ray origin; dirs: (3, M) directions (any length), coordinate-major.
        v0: (3, M) first corner of each ray's triangle; e1, e2: (3, M) its edges from v0 to corners 1, 2.

    Returns:
        t (M,) with hit = origin + t dirs; u, v (M,) barycentric weights of corners 1 and 2.
        NaN t for rays parallel to their triangle.
    """
    p = _cross3(dirs, e2)
    det = _dot3(e1, p)
    s = origin[:, None] - v0
    q = _cross3(s, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.abs(det) > 1e-18, 1.0 / det, np.nan)
    return _dot3(e2, q) * inv, _dot3(s, p) * inv, _dot3(dirs, q) * inv
