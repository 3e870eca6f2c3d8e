"""The modeler's round trip: a model file out to a skinned glTF for Blender (or any glTF tool), and the
edited rig back into a model file.

Out (:func:`export_model_glb`): the template (rest pose, mean shape) skinned to one node per joint,
named by the model's joint names, with its weights; the 32 landmarks as empties named
``landmark:<name>``; the shape components as morph targets ``shape_00``, ... (a target's weight 1 is
one standard deviation of that component, ``shapedirs[:, :, k]``). Axes as :mod:`goatlab.model.gltf`
converts them, so Blender shows the goat Z-up with its head toward +X.

Back (:func:`import_model_glb`): what a modeler edits is the rig, so two things come back:

- **joint positions**: a joint's place in the bind pose (the inverse of its inverse bind matrix,
  which Blender's exporter writes from the armature's edit bones, whatever pose it was left in);
  moved joints get new regressor rows (:func:`goatlab.template.rebind.rebind_regressor`, refused for
  a joint outside the body);
- **skinning weights**: vertices whose weights were repainted keep the painted weights (renormalised
  to sum to one exactly); where joints moved and nothing was repainted, the weights are rebound
  for the moved joints as the rig app does (:func:`goatlab.template.rebind.rebind_weights`).

The surface, the landmarks and the shape space are the base model's: the file's vertices are matched
to the base's by position (a glTF tool may reorder or split vertices), and a file whose surface or
triangles differ from the base's is refused, as are a changed skeleton (joint names, parents) and
weights that do not sum to one. Every refusal is one line naming the file.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from goatlab.io.errors import GoatlabInputError
from goatlab.model.gltf import SkinnedMesh, export_skinned_glb, read_skinned_glb
from goatlab.model.model_file import ModelData
from goatlab.template.rebind import moved_joints, rebind_regressor, rebind_weights, rest_joints

LANDMARK_PREFIX = "landmark:"
TARGET_PREFIX = "shape_"
SAME_PLACE_M = 1e-5  # a file's vertex this close to a base vertex is that vertex (float32 keeps ~1e-7 m)
WEIGHT_SUM_SLACK = 1e-3  # a vertex's weights may sum to 1 within this (a tool's float32 normalising)
REPAINTED = 1e-4  # a weight that changed by more than this was repainted


def export_model_glb(model: ModelData, path: str | os.PathLike) -> Path:
    """Write ``model``'s rigged template as a skinned ``.glb`` (atomically, the previous file kept).

    Returns:
        The path written.
    """
    landmarks = model.landmark_positions(model.v_template.astype(np.float64))
    return export_skinned_glb(
        path,
        model.v_template,
        model.f,
        model.weights,
        rest_joints(model),
        model.parents,
        [str(n) for n in model.joint_names],
        model.part_labels,
        morph_targets=np.moveaxis(model.shapedirs.astype(np.float64), 2, 0),
        target_names=[f"{TARGET_PREFIX}{k:02d}" for k in range(model.num_betas)],
        markers={f"{LANDMARK_PREFIX}{n}": p for n, p in zip(model.landmark_names, landmarks)},
    )


@dataclasses.dataclass
class ImportedRig:
    """A model file's rig edited in a glTF tool, back on the base model."""

    model: ModelData  # the base model with the edited regressor and weights
    moved: tuple[str, ...]  # the joints whose rest position changed
    repainted: int  # vertices whose weights were painted in the file
    rebound: bool  # whether the weights were rebound for the moved joints (nothing was repainted)

    def summary(self) -> str:
        """One line: what came back."""
        moved = ", ".join(self.moved) if self.moved else "none"
        weights = (f"{self.repainted} vertices repainted" if self.repainted
                   else "weights rebound for the moved joints" if self.rebound else "weights unchanged")  # fmt: skip
        return f"moved joints: {moved}; {weights}"


def import_model_glb(path: str | os.PathLike, base: ModelData) -> ImportedRig:
    """The rig of an edited ``.glb`` (made by :func:`export_model_glb`, then edited) on ``base``.

    Raises:
        GoatlabInputError: naming the file, for an unreadable file, a changed skeleton or surface,
            weights that do not sum to one, a moved joint outside the body, or a result that is not a
            valid model.
    """
    path = Path(path)
    mesh = read_skinned_glb(path)
    order = _joint_order(mesh, base, path)
    match = _vertex_match(mesh, base, path)
    weights = mesh.weights[np.ix_(match, order)]
    sums = weights.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > WEIGHT_SUM_SLACK)
    if len(bad) or (weights < 0).any():
        where = f"{len(bad)} vertices, e.g. vertex {bad[0]} sums to {sums[bad[0]]:.3f}" if len(bad) else "negative weights"
        raise GoatlabInputError(f"{path}: skinning weights must sum to one per vertex ({where}); normalise them")
    bind = np.linalg.inv(mesh.inverse_bind_matrices[order])[:, :3, 3]
    rest = rest_joints(base)
    moved = moved_joints(base, bind)
    joints = rest.copy()
    joints[moved] = bind[moved]
    painted = np.flatnonzero(np.abs(weights - base.weights).max(axis=1) > REPAINTED)
    try:
        regressor = rebind_regressor(base, joints)
        if len(painted):
            new_weights = base.weights.copy()
            new_weights[painted] = (weights[painted] / sums[painted, None]).astype(new_weights.dtype)
        else:
            new_weights = rebind_weights(base, joints)
    except GoatlabInputError as e:
        raise GoatlabInputError(f"{path}: {e}") from None
    model = dataclasses.replace(base, J_regressor=regressor, weights=new_weights, extras=dict(base.extras))
    model.validate(str(path))
    names = tuple(str(base.joint_names[j]) for j in moved)
    return ImportedRig(model, names, len(painted), bool(len(moved)) and not len(painted))


def _joint_order(mesh: SkinnedMesh, base: ModelData, path: Path) -> np.ndarray:
    """(J,) the file's joint index of each of ``base``'s joints; refuses another skeleton."""
    position = {name: k for k, name in enumerate(mesh.joint_names)}
    names = [str(n) for n in base.joint_names]
    missing = [n for n in names if n not in position]
    extra = sorted(set(position) - set(names))
    if missing or extra:
        what = (f"lacks the joints {', '.join(missing[:6])}" if missing else "") + \
            ("; " if missing and extra else "") + (f"has joints the model lacks: {', '.join(extra[:6])}" if extra else "")
        raise GoatlabInputError(f"{path}: the skeleton changed: it {what}")
    order = np.array([position[n] for n in names])
    parents = np.array([-1 if p < 0 else int(np.flatnonzero(order == p)[0]) for p in mesh.parents[order]])
    changed = [names[j] for j in np.flatnonzero(parents != base.parents)]
    if changed:
        raise GoatlabInputError(f"{path}: the skeleton changed: other parents for {', '.join(changed[:6])}")
    return order


def _vertex_match(mesh: SkinnedMesh, base: ModelData, path: Path) -> np.ndarray:
    """(N,) the file's vertex at the place of each base vertex; refuses a changed surface or triangles."""
    template = base.v_template.astype(np.float64)
    distance, match = cKDTree(mesh.vertices).query(template)
    off = np.flatnonzero(distance > SAME_PLACE_M)
    back, to_base = cKDTree(template).query(mesh.vertices)
    added = int((back > SAME_PLACE_M).sum())
    if len(off) or added:
        raise GoatlabInputError(f"{path}: the surface changed ({len(off)} of the model's {len(template)} vertices "
                                f"moved or gone, {added} new): only the rig (joints, weights) comes back")  # fmt: skip
    faces = {tuple(sorted(f)) for f in to_base[mesh.faces].tolist()}
    if faces != {tuple(sorted(f)) for f in base.f.tolist()}:
        raise GoatlabInputError(f"{path}: the triangles changed ({len(faces)} against the model's {len(base.f)}): "
                                "only the rig (joints, weights) comes back")  # fmt: skip
    return match
