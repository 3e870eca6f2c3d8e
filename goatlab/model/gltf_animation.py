"""A skinned glTF mesh posed by its own animations (``.glb`` or ``.gltf`` with its ``.bin``).

:func:`read_animated_skin` reads the skinned mesh (:func:`goatlab.model.gltf.read_skinned_glb`'s
:class:`~goatlab.model.gltf.SkinnedMesh`), the whole node tree in its stored pose and every animation;
:meth:`AnimatedSkin.pose` poses the mesh at time ``t`` of a named animation by linear blend skinning
(:func:`goatlab.model.lbs.skin_vertices`) with the glTF rule ``v' = sum_j w_j (W_j @ IBM_j) [v, 1]``,
``W_j`` the joint node's world matrix with the animated channels applied to every node of the tree
(joints and their non-joint ancestors alike).

Sampling follows the glTF 2.0 specification: ``LINEAR`` interpolates translation and scale linearly
and rotation by spherical linear interpolation (the shorter arc), ``STEP`` holds the previous
keyframe, ``CUBICSPLINE`` is the cubic Hermite spline of the specification (in-tangent, value,
out-tangent per keyframe; rotations normalised after); before the first keyframe and after the last
a channel holds its end value. ``weights`` (morph target) channels are refused. Arrays are in
goatlab's Z-up frame (the fixed rotation of :mod:`goatlab.model.gltf`), lengths in the file's unit.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pygltflib as gl
import torch
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError
from goatlab.model.gltf import _C4, SkinnedMesh, _buffer_bytes, _local_matrix, _read_accessor, _read_skinned, read_gltf_with
from goatlab.model.lbs import skin_vertices

INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_PATH_WIDTHS = {"translation": 3, "rotation": 4, "scale": 3}


@dataclasses.dataclass(frozen=True)
class Channel:
    """One animated property of one node.

    Attributes:
        node: the target node's index in the file.
        path: ``"translation"``, ``"rotation"`` (quaternion x, y, z, w) or ``"scale"``.
        times: (K,) float64 keyframe times, seconds, increasing.
        values: (K, W) float64 keyframe values (W = 3, or 4 for rotation), the file's glTF (Y-up) axes
            as the node's local transform is; for ``CUBICSPLINE`` (K, 3, W): in-tangent, value,
            out-tangent.
        interpolation: one of :data:`INTERPOLATIONS`.
    """

    node: int
    path: str
    times: np.ndarray
    values: np.ndarray
    interpolation: str

    def at(self, t: float) -> np.ndarray:
        """(W,) the channel's value at time ``t`` (seconds), held at its ends."""
        times, k = self.times, len(self.times)
        if self.interpolation == "CUBICSPLINE":
            key = self.values[:, 1]
        else:
            key = self.values
        if k == 1 or t <= times[0]:
            return self._unit(key[0])
        if t >= times[-1]:
            return self._unit(key[-1])
        i = int(np.searchsorted(times, t, side="right")) - 1
        span = times[i + 1] - times[i]
        u = (t - times[i]) / span
        if self.interpolation == "STEP":
            return self._unit(key[i])
        if self.interpolation == "CUBICSPLINE":
            out_tangent, in_tangent = self.values[i, 2], self.values[i + 1, 0]
            u2, u3 = u * u, u * u * u
            value = ((2 * u3 - 3 * u2 + 1) * key[i] + (u3 - 2 * u2 + u) * span * out_tangent
                     + (-2 * u3 + 3 * u2) * key[i + 1] + (u3 - u2) * span * in_tangent)  # fmt: skip
            return self._unit(value)
        if self.path == "rotation":
            return _slerp(key[i], key[i + 1], u)
        return (1.0 - u) * key[i] + u * key[i + 1]

    def _unit(self, value: np.ndarray) -> np.ndarray:
        """``value``, a rotation's quaternion normalised."""
        if self.path != "rotation":
            return value
        return value / max(float(np.linalg.norm(value)), tol.ZERO)


def _slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """(4,) unit quaternion a share ``u`` of the shorter arc from ``q0`` to ``q1`` (x, y, z, w)."""
    q0 = q0 / max(float(np.linalg.norm(q0)), tol.ZERO)
    q1 = q1 / max(float(np.linalg.norm(q1)), tol.ZERO)
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 1.0 - tol.UNIT:  # nearly equal: the linear blend, renormalised
        q = (1.0 - u) * q0 + u * q1
        return q / np.linalg.norm(q)
    theta = np.arccos(min(dot, 1.0))
    return (np.sin((1.0 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta)


@dataclasses.dataclass(frozen=True)
class Animation:
    """A named animation: its channels and its duration (the last keyframe time, seconds)."""

    name: str
    channels: tuple[Channel, ...]

    @property
    def duration(self) -> float:
        """Seconds from time 0 to the last keyframe of any channel."""
        return float(max(c.times[-1] for c in self.channels))


@dataclasses.dataclass
class AnimatedSkin:
    """A skinned mesh with its node tree and animations (goatlab's Z-up frame, the file's unit).

    Attributes:
        mesh: the skinned mesh (rest vertices, faces, weights, inverse bind matrices).
        joint_nodes: (J,) int64 the skin's joints as node indices, in the skin's order.
        node_parents: (nodes,) int64 each node's parent, -1 for a scene root.
        node_local: (nodes, 4, 4) float64 each node's stored local matrix (glTF axes).
        node_trs: (nodes, 10) float64 each node's stored translation (3), rotation quaternion (4, x y z w)
            and scale (3); NaN rows for nodes given by ``matrix`` (which no channel may target).
        animations: name -> :class:`Animation`, in the file's order.
    """

    mesh: SkinnedMesh
    joint_nodes: np.ndarray
    node_parents: np.ndarray
    node_local: np.ndarray
    node_trs: np.ndarray
    animations: dict[str, Animation]

    def animation(self, name: str) -> Animation:
        """The animation called ``name``, or the one whose name is ``name`` followed by ``_`` and a
        suffix (``"walk"`` for ``"walk_CINEMA_4D_Main"``) when exactly one is.

        Raises:
            GoatlabInputError: no such animation (the message lists the names).
        """
        if name in self.animations:
            return self.animations[name]
        matches = [a for key, a in self.animations.items() if key.startswith(name + "_")]
        if len(matches) == 1:
            return matches[0]
        raise GoatlabInputError(f"no animation {name!r} in the file; it has: {', '.join(self.animations)}")

    def world_matrices(self, animation: str | None = None, t: float = 0.0) -> np.ndarray:
        """(nodes, 4, 4) float64 world matrices of every node (glTF axes) at time ``t`` (seconds) of
        ``animation`` (None: the stored pose)."""
        local = self.node_local.copy()
        if animation is not None:
            trs = self.node_trs.copy()
            offset = {"translation": 0, "rotation": 3, "scale": 7}
            for channel in self.animation(animation).channels:
                start = offset[channel.path]
                trs[channel.node, start : start + _PATH_WIDTHS[channel.path]] = channel.at(t)
            moved = sorted({c.node for c in self.animation(animation).channels})
            local[moved] = [_trs_matrix(trs[n]) for n in moved]
        world = np.empty_like(local)
        for n in _parents_first(self.node_parents):
            p = self.node_parents[n]
            world[n] = local[n] if p < 0 else world[p] @ local[n]
        return world

    def skinning_transforms(self, animation: str | None = None, t: float = 0.0) -> np.ndarray:
        """(J, 4, 4) float64 ``W_j @ IBM_j`` per joint in goatlab's Z-up frame (see :meth:`world_matrices`)."""
        world = _C4.T @ self.world_matrices(animation, t)[self.joint_nodes] @ _C4
        return world @ self.mesh.inverse_bind_matrices

    def pose(self, animation: str | None = None, t: float = 0.0) -> np.ndarray:
        """(N, 3) float64 vertices skinned at time ``t`` (seconds) of ``animation`` (None: the stored
        pose), goatlab's Z-up frame, the file's unit."""
        transforms = torch.as_tensor(self.skinning_transforms(animation, t))[None]
        rest = torch.as_tensor(self.mesh.vertices)[None]
        return skin_vertices(rest, torch.as_tensor(self.mesh.weights), transforms)[0].numpy()


def _trs_matrix(trs: np.ndarray) -> np.ndarray:
    """(4, 4) the local matrix ``T @ R @ S`` of a (10,) translation, quaternion (x, y, z, w), scale."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(trs[3:7]).as_matrix() * trs[7:10][None, :]
    m[:3, 3] = trs[:3]
    return m


def _parents_first(parents: np.ndarray) -> list[int]:
    """Node indices ordered so that every parent comes before its children."""
    children: dict[int, list[int]] = {}
    for n, p in enumerate(parents):
        children.setdefault(int(p), []).append(n)
    order, stack = [], list(reversed(children.get(-1, [])))
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(reversed(children.get(n, [])))
    return order


def read_animated_skin(path: str | os.PathLike) -> AnimatedSkin:
    """Read the first skinned mesh of a glTF file, its node tree and all its animations.

    Raises:
        GoatlabInputError: a missing or unreadable file, one without a skinned mesh, an animation
            channel that targets morph weights or a node given by ``matrix``, an unknown
            interpolation, or keyframe times that do not increase; the one-line message names the file.
    """
    return read_gltf_with(path, _read_animated)


def _read_animated(gltf: gl.GLTF2) -> AnimatedSkin:
    """The :class:`AnimatedSkin` of a loaded file; ValueError when malformed."""
    mesh = _read_skinned(gltf)
    skinned_node = next(n for n in gltf.nodes if n.mesh is not None and n.skin is not None)
    joint_nodes = np.asarray(gltf.skins[skinned_node.skin].joints, dtype=np.int64)
    n = len(gltf.nodes)
    parents = np.full(n, -1, dtype=np.int64)
    for i, node in enumerate(gltf.nodes):
        for c in node.children or []:
            parents[c] = i  # read_skinned checked the tree: every child has one parent, no cycle
    local = np.stack([_local_matrix(node) for node in gltf.nodes])
    trs = np.full((n, 10), np.nan)
    for i, node in enumerate(gltf.nodes):
        if node.matrix is None:
            trs[i] = np.concatenate([node.translation or [0.0, 0.0, 0.0], node.rotation or [0.0, 0.0, 0.0, 1.0],
                                     node.scale or [1.0, 1.0, 1.0]])  # fmt: skip
    blobs = [_buffer_bytes(gltf, b) for b in gltf.buffers]
    animations: dict[str, Animation] = {}
    for k, anim in enumerate(gltf.animations or []):
        name = anim.name or f"animation_{k}"
        channels = tuple(_read_channel(gltf, blobs, anim, c, trs, name) for c in anim.channels)
        if channels:
            animations[name] = Animation(name, channels)
    return AnimatedSkin(mesh, joint_nodes, parents, local, trs, animations)


def _read_channel(
    gltf: gl.GLTF2, blobs: list[bytes], anim: gl.Animation, channel: gl.AnimationChannel, trs: np.ndarray, name: str
) -> Channel:  # fmt: skip
    """One channel of animation ``name``, checked."""
    target = channel.target
    if target.path not in _PATH_WIDTHS:
        raise ValueError(f"animation {name!r} animates {target.path!r}, which is not supported (only TRS)")
    if target.node is None or not 0 <= target.node < len(trs) or np.isnan(trs[target.node, 0]):
        raise ValueError(f"animation {name!r} targets node {target.node}, which is missing or given by a matrix")
    sampler = anim.samplers[channel.sampler]
    interpolation = sampler.interpolation or "LINEAR"
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"animation {name!r} uses interpolation {interpolation!r}; known: {', '.join(INTERPOLATIONS)}")
    times = _read_accessor(gltf, blobs, sampler.input)[:, 0]
    values = _read_accessor(gltf, blobs, sampler.output)
    width = _PATH_WIDTHS[target.path]
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if len(times) == 0 or np.any(np.diff(times) <= 0) or not np.isfinite(times).all():
        raise ValueError(f"animation {name!r}: keyframe times are empty, not finite or not increasing")
    if values.shape != (per_key * len(times), width) or not np.isfinite(values).all():
        raise ValueError(f"animation {name!r}: {values.shape[0]} {target.path} values for {len(times)} keyframes")
    if per_key == 3:
        values = values.reshape(len(times), 3, width)
    return Channel(int(target.node), target.path, times, values.astype(np.float64), interpolation)
