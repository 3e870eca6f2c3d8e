"""Skinned glTF 2.0 export (binary, ``.glb``) and import (``.glb``, or ``.gltf`` with its ``.bin``).

Coordinates: goatlab's frame is metres, +Z up, +X toward the head; glTF's is metres, +Y up. The
export applies the fixed Z-up -> Y-up rotation ``(x, y, z) -> (x, z, -y)`` (-90 degrees about X,
the same conversion as Blender's glTF exporter, so Blender's importer shows the goat Z-up with its
head toward +X), and :func:`read_skinned_glb` applies its inverse ``(x, y, z) -> (x, -z, y)`` to
every file it reads, so its arrays are always in the Z-up frame. Points are rotated and 4x4 matrices
are conjugated (``C M C^T``); as ``C`` is a signed permutation both are exact, so an export followed
by a read returns the same numbers (to the float32 precision of the file's binary data).

Skinning follows the glTF definition: a rest-frame vertex ``v`` goes to
``sum_j w_j (W_j @ IBM_j) [v, 1]`` with ``W_j`` the joint node's world matrix and ``IBM_j`` its
inverse bind matrix; as the glTF specification requires, the transform of the skinned mesh's own
node is ignored (the joints alone place the mesh).
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import BinaryIO, TypeVar

import numpy as np
import pygltflib as gl
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.io.atomic import atomic_write
from goatlab.io.errors import GoatlabInputError
from goatlab.model.detail_basis import vertex_normals

# p_gltf = C @ p_goat: Z-up, +X forward  ->  Y-up.
_C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_C4 = np.eye(4)
_C4[:3, :3] = _C

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENT_DTYPES = {
    gl.BYTE: np.int8,
    gl.UNSIGNED_BYTE: np.uint8,
    gl.SHORT: np.int16,
    gl.UNSIGNED_SHORT: np.uint16,
    gl.UNSIGNED_INT: np.uint32,
    gl.FLOAT: np.float32,
}
_TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_PART_LABEL_ATTRIBUTE = "_PART_LABEL"  # application-specific vertex attribute (float32 SCALAR)


@dataclasses.dataclass
class SkinnedMesh:
    """A skinned mesh read from a glTF file, in goatlab's Z-up frame (the file's length unit).

    Joint order is the skin's ``joints`` list.
    """

    vertices: np.ndarray  # (N, 3) float64 rest-frame (bind) vertices
    faces: np.ndarray  # (F, 3) int64 vertex indices
    weights: np.ndarray  # (N, J) float64 dense skinning weights
    joint_names: tuple[str, ...]  # (J,)
    parents: np.ndarray  # (J,) int64 index of the parent in the skin, -1 when the parent is not a joint
    inverse_bind_matrices: np.ndarray  # (J, 4, 4) float64
    joint_world_rest: np.ndarray  # (J, 4, 4) float64 world matrices of the joint nodes as stored
    part_labels: np.ndarray | None = None  # (N,) int64, when the file has goatlab's part labels
    morph_targets: np.ndarray | None = None  # (K, N, 3) float64 POSITION displacements, when the mesh has targets
    target_names: tuple[str, ...] = ()  # (K,) the targets' names (the mesh's ``extras.targetNames``)
    markers: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # empties' names -> (3,) world position

    @property
    def joint_positions(self) -> np.ndarray:
        """(J, 3) world positions of the joints in the stored rest pose."""
        return self.joint_world_rest[:, :3, 3]


# ----------------------------------------------------------------------------------------------------
# Export


def export_skinned_glb(
    path: str | os.PathLike,
    vertices: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    joints: np.ndarray,
    parents: Sequence[int] | np.ndarray,
    joint_names: Sequence[str],
    part_labels: np.ndarray | None = None,
    *,
    joint_rotations: np.ndarray | None = None,
    inverse_bind_matrices: np.ndarray | None = None,
    morph_targets: np.ndarray | None = None,
    target_names: Sequence[str] = (),
    markers: Mapping[str, np.ndarray] | None = None,
    keep_previous: bool = True,
) -> Path:
    """Write a skinned mesh and its armature as a ``.glb`` (atomically, keeping the previous file).

    The file holds one mesh (POSITION, NORMAL, JOINTS_n/WEIGHTS_n with as many sets of 4 influences
    as the most influenced vertex needs, so no weight is dropped; weights float32; part labels as the
    float32 attribute ``_PART_LABEL``), one node per joint with its translation relative to its
    parent (the root at its world position), a skin whose ``skeleton`` is the root joint, and a
    scene holding the root joint and the mesh node side by side (the layout Blender imports as an
    armature with a parented, skinned mesh). See the module docstring for the axis conversion.

    Args:
        path: target ``.glb``.
        vertices: (N, 3) rest-pose vertices, metres (goatlab frame).
        faces: (F, 3) triangle vertex indices.
        weights: (N, J) non-negative skinning weights, rows summing to 1.
        joints: (J, 3) rest joint positions in world, metres.
        parents: (J,) parent index of each joint, -1 for the single root.
        joint_names: (J,) joint node names.
        part_labels: optional (N,) integer part code per vertex.
        joint_rotations: optional (J, 3, 3) world rotation of each joint's frame in the rest pose
            (default identity, which gives identity node rotations).
        inverse_bind_matrices: optional (J, 4, 4) (default: the inverse of each joint's world
            matrix, so the rest pose is the bind pose).
        morph_targets: optional (K, N, 3) vertex displacements, metres, written as the mesh's morph
            targets (POSITION only, float32) with default weights 0; ``target_names`` (K,) name them
            (the mesh's ``extras.targetNames``, which Blender reads as shape-key names).
        markers: optional name -> (3,) world position, metres: one empty node each at the top of the
            scene (Blender imports them as empties).
        keep_previous: keep a replaced file as ``<stem>.prev.glb``.

    Returns:
        The path written.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    weights = np.asarray(weights, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    if joint_rotations is None:
        rotations = np.broadcast_to(np.eye(3), (len(joints), 3, 3))
    else:
        rotations = np.asarray(joint_rotations, dtype=np.float64)
    _check_export_inputs(vertices, faces, weights, joints, parents, joint_names, part_labels, rotations)
    if inverse_bind_matrices is not None and np.shape(inverse_bind_matrices) != (len(joints), 4, 4):
        raise ValueError(f"export_skinned_glb: inverse_bind_matrices must be ({len(joints)}, 4, 4)")
    world = np.tile(np.eye(4), (len(joints), 1, 1))
    world[:, :3, :3] = rotations
    world[:, :3, 3] = joints
    world_gltf = _C4 @ world @ _C4.T
    if inverse_bind_matrices is None:
        ibm_gltf = _rigid_inverse(world_gltf)
    else:
        ibm_gltf = _C4 @ np.asarray(inverse_bind_matrices, dtype=np.float64) @ _C4.T

    builder = _BufferBuilder()
    attributes = _mesh_attributes(builder, vertices @ _C.T, faces, weights, part_labels)
    indices = builder.add(faces.reshape(-1).astype(np.uint32), "SCALAR", _ELEMENT_ARRAY_BUFFER)
    ibm_accessor = builder.add(ibm_gltf.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4", None)
    targets, mesh_extras = _morph_targets(builder, morph_targets, target_names, len(vertices))
    primitive = gl.Primitive(attributes=attributes, indices=indices, mode=gl.TRIANGLES, targets=targets)
    nodes, root = _joint_nodes(world_gltf, parents, joint_names)
    nodes.append(gl.Node(name="goat_mesh", mesh=0, skin=0))
    tops = [root, len(nodes) - 1]
    for name, position in (markers or {}).items():
        tops.append(len(nodes))
        nodes.append(gl.Node(name=str(name), translation=(_C @ np.asarray(position, dtype=np.float64)).tolist()))
    gltf = gl.GLTF2(
        asset=gl.Asset(generator="goatlab", version="2.0"),
        scene=0,
        scenes=[gl.Scene(nodes=tops)],
        nodes=nodes,
        meshes=[gl.Mesh(name="goat", primitives=[primitive], weights=[0.0] * len(targets) or None,
                        extras=mesh_extras)],  # fmt: skip
        skins=[gl.Skin(name="goat_armature", joints=list(range(len(joints))), skeleton=root,
                       inverseBindMatrices=ibm_accessor)],  # fmt: skip
        **builder.finish(),
    )
    gltf.set_binary_blob(bytes(builder.blob))
    chunks = gltf.save_to_bytes()

    def write(f: BinaryIO) -> None:
        for chunk in chunks:
            f.write(chunk)

    return atomic_write(path, write, keep_previous)


def _check_export_inputs(
    vertices: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    joints: np.ndarray,
    parents: np.ndarray,
    joint_names: Sequence[str],
    part_labels: np.ndarray | None,
    rotations: np.ndarray,
) -> None:
    """Raise ValueError for inconsistent export arguments (shapes as in :func:`export_skinned_glb`)."""
    n, j = len(vertices), len(joints)

    def need(ok: bool, message: str) -> None:
        if not ok:
            raise ValueError(f"export_skinned_glb: {message}")

    need(vertices.ndim == 2 and vertices.shape[1] == 3 and n > 0, "vertices must be (N, 3), N > 0")
    need(bool(np.isfinite(vertices).all()), "vertices must be finite")
    need(faces.ndim == 2 and faces.shape[1] == 3 and len(faces) > 0, "faces must be (F, 3), F > 0")
    need(0 <= faces.min() and faces.max() < n, "faces refer to missing vertices")
    need(joints.ndim == 2 and joints.shape[1] == 3 and 0 < j <= 65536, "joints must be (J, 3), 0 < J <= 65536")
    need(weights.shape == (n, j), f"weights must be ({n}, {j})")
    need(bool(np.isfinite(weights).all() and (weights >= 0).all()), "weights must be finite and non-negative")
    need(parents.shape == (j,) and len(joint_names) == j, f"parents and joint_names must have {j} entries")
    need(part_labels is None or np.shape(part_labels) == (n,), f"part_labels must be ({n},)")
    need(rotations.shape == (j, 3, 3) and _are_rotations(rotations), "joint_rotations must be (J, 3, 3) rotations")


def _are_rotations(rotations: np.ndarray) -> bool:
    """Whether every (3, 3) matrix of ``rotations`` (..., 3, 3) is a proper rotation."""
    gram = rotations @ np.swapaxes(rotations, -1, -2)
    return bool(np.abs(gram - np.eye(3)).max(initial=0.0) < tol.UNIT and (np.linalg.det(rotations) > 0).all())


def _children_lists(parents: np.ndarray) -> tuple[int, list[list[int]]]:
    """The root and each joint's children of a tree given by ``parents`` (J,); ValueError if not a tree."""
    roots = [i for i, p in enumerate(parents) if p == -1]
    if len(roots) != 1 or not all(-1 <= p < len(parents) for p in parents):
        raise ValueError("export_skinned_glb: parents must form one tree with a single root (-1)")
    children: list[list[int]] = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0:
            children[p].append(i)
    reached, stack = 0, [roots[0]]
    while stack:
        reached += 1
        stack.extend(children[stack.pop()])
    if reached != len(parents):
        raise ValueError("export_skinned_glb: parents contain a cycle")
    return roots[0], children


def _rigid_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): ``[R^T, -R^T t]``, no general matrix inversion."""
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out = np.zeros_like(m)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ m[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _joint_nodes(world: np.ndarray, parents: np.ndarray, names: Sequence[str]) -> tuple[list[gl.Node], int]:
    """Joint nodes (TRS relative to the parent) from world matrices (J, 4, 4); returns (nodes, root)."""
    root, children = _children_lists(parents)
    nodes = []
    for i, p in enumerate(parents):
        local = world[i] if p < 0 else _rigid_inverse(world[p]) @ world[i]
        rot = local[:3, :3]
        quat = None if np.array_equal(rot, np.eye(3)) else Rotation.from_matrix(rot).as_quat().tolist()
        translation = local[:3, 3].tolist()
        nodes.append(gl.Node(name=str(names[i]), translation=translation, rotation=quat, children=children[i]))
    return nodes, root


def _mesh_attributes(
    builder: _BufferBuilder,
    vertices: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    part_labels: np.ndarray | None,
) -> gl.Attributes:
    """Add the vertex attribute accessors (vertices (N, 3) already in glTF axes) and name them."""
    positions = vertices.astype(np.float32)
    attrs: dict[str, int] = {
        "POSITION": builder.add(positions, "VEC3", _ARRAY_BUFFER, bounds=True),
        "NORMAL": builder.add(vertex_normals(vertices, faces).astype(np.float32), "VEC3", _ARRAY_BUFFER),
    }
    joint_dtype = np.uint8 if weights.shape[1] <= 256 else np.uint16
    for k, (idx, w) in enumerate(_pack_influences(weights)):
        attrs[f"JOINTS_{k}"] = builder.add(idx.astype(joint_dtype), "VEC4", _ARRAY_BUFFER)
        attrs[f"WEIGHTS_{k}"] = builder.add(w.astype(np.float32), "VEC4", _ARRAY_BUFFER)
    if part_labels is not None:
        labels = np.asarray(part_labels, dtype=np.float32)
        attrs[_PART_LABEL_ATTRIBUTE] = builder.add(labels, "SCALAR", _ARRAY_BUFFER)
    return gl.Attributes(**attrs)


def _morph_targets(
    builder: _BufferBuilder, displacements: np.ndarray | None, names: Sequence[str], n: int
) -> tuple[list[dict[str, int]], dict]:
    """The primitive's ``targets`` (one POSITION accessor each, glTF axes, with the bounds glTF requires)
    and the mesh's ``extras`` naming them, from displacements (K, N, 3) in goatlab's frame."""
    if displacements is None:
        return [], {}
    d = np.asarray(displacements, dtype=np.float64)
    if d.ndim != 3 or d.shape[1:] != (n, 3) or not np.isfinite(d).all():
        raise ValueError(f"export_skinned_glb: morph_targets must be finite (K, {n}, 3)")
    if len(names) != len(d):
        raise ValueError(f"export_skinned_glb: target_names must have {len(d)} entries")
    targets = [{"POSITION": builder.add((t @ _C.T).astype(np.float32), "VEC3", _ARRAY_BUFFER, bounds=True)} for t in d]
    return targets, {"targetNames": [str(x) for x in names]}


def _pack_influences(weights: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Non-zero weights (N, J) as sets of 4 (joint, weight) pairs per vertex, heaviest first.

    Returns:
        One (joints (N, 4) int, weights (N, 4) float) pair per JOINTS_k/WEIGHTS_k set; unused slots
        hold joint 0 with weight 0.
    """
    n_sets = max(1, -(-int((weights > 0).sum(1).max()) // 4))
    order = np.argsort(-weights, axis=1, kind="stable")[:, : 4 * n_sets]
    if order.shape[1] < 4 * n_sets:  # fewer than 4 joints in all
        order = np.pad(order, ((0, 0), (0, 4 * n_sets - order.shape[1])))
    w = np.take_along_axis(weights, order, axis=1)
    w[:, weights.shape[1] :] = 0.0  # the padding columns added above
    order = np.where(w > 0, order, 0)
    return [(order[:, 4 * k : 4 * k + 4], w[:, 4 * k : 4 * k + 4]) for k in range(n_sets)]


class _BufferBuilder:
    """Collects arrays into one binary buffer, one 4-byte-aligned buffer view and accessor each."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[gl.BufferView] = []
        self.accessors: list[gl.Accessor] = []

    def add(self, data: np.ndarray, type_: str, target: int | None, bounds: bool = False) -> int:
        """Append ``data`` ((count,) or (count, width)) as an accessor of ``type_``; return its index."""
        component = {np.dtype(v): k for k, v in _COMPONENT_DTYPES.items()}[data.dtype]
        raw = np.ascontiguousarray(data).astype(data.dtype.newbyteorder("<")).tobytes()
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        self.views.append(gl.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(raw), target=target))
        self.blob.extend(raw)
        flat = data.reshape(len(data), -1)
        self.accessors.append(
            gl.Accessor(
                bufferView=len(self.views) - 1, byteOffset=0, componentType=component, count=len(data), type=type_,
                max=flat.max(0).tolist() if bounds else None, min=flat.min(0).tolist() if bounds else None,
            )
        )  # fmt: skip
        return len(self.accessors) - 1

    def finish(self) -> dict:
        """Pad the blob; ``buffers``/``bufferViews``/``accessors`` arguments for :class:`pygltflib.GLTF2`."""
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        buffers = [gl.Buffer(byteLength=len(self.blob))]
        return {"buffers": buffers, "bufferViews": self.views, "accessors": self.accessors}


# ----------------------------------------------------------------------------------------------------
# Import


def read_skinned_glb(path: str | os.PathLike) -> SkinnedMesh:
    """Read the first skinned mesh of a ``.glb`` or a ``.gltf`` with its ``.bin`` (any producer), in
    goatlab's Z-up frame.

    All triangle primitives of the mesh are concatenated. Accessors may be float, (normalized)
    unsigned byte/short or any other glTF component type, interleaved (``byteStride``) or not; nodes
    may use ``matrix`` or TRS. See the module docstring for the axis conversion and skinning rule.

    Raises:
        GoatlabInputError: a missing or unreadable file, one without a skinned mesh, or a broken
            structure; the one-line message names the file.
    """
    return read_gltf_with(path, _read_skinned)


T = TypeVar("T")
# What a reader of a loaded file may raise on a malformed one (turned into one GoatlabInputError line).
_MALFORMED = (ValueError, IndexError, KeyError, TypeError, AttributeError, OSError, struct.error, json.JSONDecodeError)


def read_gltf_with(path: str | os.PathLike, read: Callable[[gl.GLTF2], T]) -> T:
    """Load a glTF file (``.glb``, or ``.gltf`` JSON with its buffers in files beside it or in data
    URIs) and return ``read(gltf)``.

    Raises:
        GoatlabInputError: a missing or unreadable file, or one ``read`` finds malformed (it raises
            ValueError or a lookup error); the one-line message names the file.
    """
    p = Path(path)
    if not p.is_file():
        raise GoatlabInputError(f"{p}: glTF file not found")
    try:
        gltf = gl.GLTF2.load_json(p) if p.suffix.lower() == ".gltf" else gl.GLTF2.load_binary(p)
        if gltf is None:
            raise ValueError("no JSON chunk")
        return read(gltf)
    except _MALFORMED as e:
        message = " ".join(str(e).split()) or type(e).__name__
        raise GoatlabInputError(f"{p}: not a usable skinned glTF file: {message}") from None


def _read_skinned(gltf: gl.GLTF2) -> SkinnedMesh:
    """The :class:`SkinnedMesh` of a loaded file; ValueError (or a lookup error) when malformed."""
    mesh_node = next((n for n in gltf.nodes if n.mesh is not None and n.skin is not None), None)
    if mesh_node is None:
        raise ValueError("it has no skinned mesh (no node with both a mesh and a skin)")
    skin = gltf.skins[mesh_node.skin]
    joint_nodes = list(skin.joints or [])
    if not joint_nodes or not all(0 <= n < len(gltf.nodes) for n in joint_nodes):
        raise ValueError("its skin has no joints or refers to missing nodes")
    blobs = [_buffer_bytes(gltf, b) for b in gltf.buffers]
    world, node_parents = _node_world_matrices(gltf)
    position = {node: k for k, node in enumerate(joint_nodes)}
    parents = np.array([position.get(node_parents[node], -1) for node in joint_nodes], dtype=np.int64)
    if skin.inverseBindMatrices is None:
        ibm = np.tile(np.eye(4), (len(joint_nodes), 1, 1))
    else:
        ibm = _read_accessor(gltf, blobs, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        if ibm.shape[0] != len(joint_nodes):
            raise ValueError(f"{ibm.shape[0]} inverse bind matrices for {len(joint_nodes)} joints")
    mesh = gltf.meshes[mesh_node.mesh]
    vertices, faces, weights, labels = _read_primitives(gltf, blobs, mesh, len(joint_nodes))
    targets = _read_morph_targets(gltf, blobs, mesh, len(vertices))
    names = (mesh.extras or {}).get("targetNames") if isinstance(mesh.extras, dict) else None
    skinned = set(joint_nodes) | {i for i, node in enumerate(gltf.nodes) if node.mesh is not None}
    empties = {node.name or f"node_{i}": _C.T @ world[i, :3, 3] for i, node in enumerate(gltf.nodes)
               if i not in skinned and not node.children and node.camera is None}  # fmt: skip
    return SkinnedMesh(
        vertices=vertices @ _C,
        faces=faces,
        weights=weights,
        joint_names=tuple(gltf.nodes[n].name or f"joint_{k}" for k, n in enumerate(joint_nodes)),
        parents=parents,
        inverse_bind_matrices=_C4.T @ ibm @ _C4,
        joint_world_rest=_C4.T @ world[joint_nodes] @ _C4,
        part_labels=labels,
        morph_targets=None if targets is None else targets @ _C,
        target_names=tuple(str(x) for x in names) if targets is not None and names and len(names) == len(targets)
        else tuple(f"target_{k}" for k in range(0 if targets is None else len(targets))),
        markers=empties,
    )


def _buffer_bytes(gltf: gl.GLTF2, buffer: gl.Buffer) -> bytes:
    """The bytes of a buffer (the GLB binary chunk, a data URI or a file beside the GLB)."""
    data = gltf.get_data_from_buffer_uri(buffer.uri)
    if data is None or len(data) < buffer.byteLength:
        raise ValueError(f"buffer {buffer.uri or '(binary chunk)'} is missing or shorter than its byteLength")
    return bytes(data)


def _node_world_matrices(gltf: gl.GLTF2) -> tuple[np.ndarray, list[int]]:
    """World matrices (nodes, 4, 4) of all nodes in their stored pose and each node's parent (-1: none)."""
    n = len(gltf.nodes)
    parent = [-1] * n
    for i, node in enumerate(gltf.nodes):
        for c in node.children or []:
            if not 0 <= c < n or parent[c] != -1 or c == i:
                raise ValueError(f"node {i} has an invalid or shared child {c}")
            parent[c] = i
    world = np.full((n, 4, 4), np.nan)
    stack = [i for i in range(n) if parent[i] == -1]
    while stack:
        i = stack.pop()
        local = _local_matrix(gltf.nodes[i])
        world[i] = local if parent[i] == -1 else world[parent[i]] @ local
        stack.extend(gltf.nodes[i].children or [])
    if not np.isfinite(world).all():
        raise ValueError("its node hierarchy has a cycle or non-finite transforms")
    return world, parent


def _local_matrix(node: gl.Node) -> np.ndarray:
    """(4, 4) local transform of a node from ``matrix`` (column-major) or translation/rotation/scale."""
    if node.matrix is not None:
        return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T
    m = np.eye(4)
    if node.rotation is not None:
        m[:3, :3] = Rotation.from_quat(node.rotation).as_matrix()  # glTF and scipy: (x, y, z, w)
    if node.scale is not None:
        m[:3, :3] = m[:3, :3] * np.asarray(node.scale, dtype=np.float64)[None, :]
    if node.translation is not None:
        m[:3, 3] = node.translation
    return m


def _read_primitives(
    gltf: gl.GLTF2, blobs: list[bytes], mesh: gl.Mesh, num_joints: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Concatenate a mesh's triangle primitives.

    Returns:
        vertices (N, 3) (glTF axes), faces (F, 3) int64, dense weights (N, J), part labels (N,) or None.
    """
    verts, faces, weights, labels = [], [], [], []
    offset = 0
    for prim in mesh.primitives:
        if prim.mode not in (None, gl.TRIANGLES):
            raise ValueError(f"primitive mode {prim.mode} is not supported (triangles only)")
        attrs = {k: v for k, v in vars(prim.attributes).items() if v is not None}
        if "POSITION" not in attrs or "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
            raise ValueError("a primitive lacks POSITION, JOINTS_0 or WEIGHTS_0")
        v = _read_accessor(gltf, blobs, attrs["POSITION"])
        f = np.arange(len(v)) if prim.indices is None else _read_accessor(gltf, blobs, prim.indices).reshape(-1)
        if f.size % 3 or (f.size and (f.min() < 0 or f.max() >= len(v))):
            raise ValueError("triangle indices are not a multiple of 3 or refer to missing vertices")
        verts.append(v)
        faces.append(f.reshape(-1, 3).astype(np.int64) + offset)
        weights.append(_dense_weights(gltf, blobs, attrs, len(v), num_joints))
        label = attrs.get(_PART_LABEL_ATTRIBUTE)
        labels.append(None if label is None else _read_accessor(gltf, blobs, label)[:, 0])
        offset += len(v)
    if not verts:
        raise ValueError("its skinned mesh has no primitives")
    part_labels = None if any(x is None for x in labels) else np.rint(np.concatenate(labels)).astype(np.int64)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(weights), part_labels


def _read_morph_targets(gltf: gl.GLTF2, blobs: list[bytes], mesh: gl.Mesh, n: int) -> np.ndarray | None:
    """(K, n, 3) POSITION displacements (glTF axes) of the mesh's morph targets, concatenated over its
    primitives as :func:`_read_primitives` concatenates their vertices; None when it has none."""
    counts = {len(p.targets or []) for p in mesh.primitives}
    if counts == {0}:
        return None
    if len(counts) != 1:
        raise ValueError("its primitives have different numbers of morph targets")
    per_primitive = []
    for prim in mesh.primitives:
        count = gltf.accessors[prim.attributes.POSITION].count
        positions = [t.get("POSITION") if isinstance(t, dict) else t.POSITION for t in prim.targets]
        per_primitive.append([np.zeros((count, 3)) if a is None else _read_accessor(gltf, blobs, a) for a in positions])
    targets = np.stack([np.concatenate(parts) for parts in zip(*per_primitive)])
    if targets.shape[1:] != (n, 3):
        raise ValueError("a morph target's POSITION does not match its primitive's vertices")
    return targets


def _dense_weights(gltf: gl.GLTF2, blobs: list[bytes], attrs: dict[str, int], n: int, num_joints: int) -> np.ndarray:
    """(n, J) weights summed from all JOINTS_k/WEIGHTS_k sets of one primitive."""
    dense = np.zeros((n, num_joints))
    rows = np.repeat(np.arange(n), 4)
    k = 0
    while f"JOINTS_{k}" in attrs:
        idx = _read_accessor(gltf, blobs, attrs[f"JOINTS_{k}"]).astype(np.int64).reshape(-1)
        w = _read_accessor(gltf, blobs, attrs[f"WEIGHTS_{k}"]).reshape(-1)
        if idx.size != 4 * n or w.size != 4 * n:
            raise ValueError(f"JOINTS_{k}/WEIGHTS_{k} do not hold 4 entries per vertex")
        if idx.min() < 0 or idx.max() >= num_joints:
            raise ValueError(f"JOINTS_{k} refers to joints outside the skin")
        np.add.at(dense, (rows, idx), w)
        k += 1
    return dense


def _read_accessor(gltf: gl.GLTF2, blobs: list[bytes], index: int) -> np.ndarray:
    """An accessor as (count, width): float64 for float or normalized data, the integer type otherwise."""
    acc = gltf.accessors[index]
    if acc.sparse is not None:
        raise ValueError(f"accessor {index} is sparse, which is not supported")
    dtype = np.dtype(_COMPONENT_DTYPES[acc.componentType]).newbyteorder("<")
    width = _TYPE_WIDTHS[acc.type]
    if acc.bufferView is None:
        data = np.zeros((acc.count, width), dtype=dtype)
    else:
        view = gltf.bufferViews[acc.bufferView]
        element = dtype.itemsize * width
        stride = view.byteStride or element
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        end = start + stride * (acc.count - 1) + element if acc.count else start
        if end > (view.byteOffset or 0) + view.byteLength or end > len(blobs[view.buffer]):
            raise ValueError(f"accessor {index} runs past its buffer view")
        data = np.ndarray((acc.count, width), dtype, blobs[view.buffer], start, (stride, dtype.itemsize)).copy()
    if dtype.kind == "f":
        return data.astype(np.float64)
    if acc.normalized:
        return np.maximum(data / np.iinfo(dtype).max, -1.0)
    return data
