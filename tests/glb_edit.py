"""A ``.glb`` edited as Blender would edit it (done with pygltflib, a third-party glTF library, on the
file's own JSON and binary data): the modeler's side of the round trip, for the tests of
``goatlab model import`` and of the rig app showing its result."""

from __future__ import annotations

import numpy as np
import pygltflib as gl

_C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # goatlab's Z-up -> glTF's Y-up


class GlbEdit:
    """A ``.glb`` opened for editing in place: accessors as numpy views of one byte buffer."""

    def __init__(self, path) -> None:
        self.gltf = gl.GLTF2.load_binary(path)
        self.blob = bytearray(self.gltf.binary_blob())

    def array(self, accessor: int) -> np.ndarray:
        acc = self.gltf.accessors[accessor]
        view = self.gltf.bufferViews[acc.bufferView]
        dtype = {gl.FLOAT: np.float32, gl.UNSIGNED_BYTE: np.uint8, gl.UNSIGNED_SHORT: np.uint16,
                 gl.UNSIGNED_INT: np.uint32}[acc.componentType]  # fmt: skip
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        return np.frombuffer(self.blob, dtype, acc.count * width, start).reshape(acc.count, width)

    def node(self, name: str) -> int:
        return next(i for i, n in enumerate(self.gltf.nodes) if n.name == name)

    def attribute(self, name: str) -> np.ndarray:
        return self.array(getattr(self.gltf.meshes[0].primitives[0].attributes, name))

    def move_joint(self, name: str, delta_m: np.ndarray) -> None:
        """Move one bone's head as Blender's edit mode does (its children stay where they are), and
        write the inverse bind matrices anew from the rest pose, as Blender's exporter does."""
        j = self.node(name)
        d = _C @ delta_m
        node = self.gltf.nodes[j]
        node.translation = (np.asarray(node.translation) + d).tolist()
        for c in node.children or []:
            child = self.gltf.nodes[c]
            child.translation = (np.asarray(child.translation) - d).tolist()
        skin = self.gltf.skins[0]
        ibm = self.array(skin.inverseBindMatrices)
        k = skin.joints.index(j)
        ibm[k, 12:15] -= d.astype(np.float32)  # identity rotations: the inverse's translation is -position

    def reorder_vertices(self, seed: int) -> None:
        """Shuffle the vertex order (every attribute and morph target, the triangles renumbered), as a
        glTF tool may write a mesh."""
        prim = self.gltf.meshes[0].primitives[0]
        n = self.gltf.accessors[prim.attributes.POSITION].count
        order = np.random.default_rng(seed).permutation(n)
        for accessor in [v for v in vars(prim.attributes).values() if v is not None] + \
                [t["POSITION"] for t in prim.targets]:  # fmt: skip
            a = self.array(accessor)
            a[:] = a[order]
        faces = self.array(prim.indices)
        faces[:] = np.argsort(order)[faces]

    def save(self, path) -> None:
        self.gltf.set_binary_blob(bytes(self.blob))
        self.gltf.save_binary(str(path))
