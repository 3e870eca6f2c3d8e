"""Rebinding the rig after its rest joints were moved (the rig editor's library), its undo and redo
(:class:`EditHistory`), and versioned saving.

Moving a joint changes two things of a model file:

- **the joint regressor**: the moved joints' rows are rebuilt with
  :func:`goatlab.template.rig.joint_regressor` (rays from the joint to the surface around it), as
  the template build does, so the joints still follow the shape space; the other rows are kept.
- **the skinning weights**: the template's weights come from the body plan's primitives (each
  primitive belongs to the bone that starts at a joint and hands over to the next one at its end).
  A joint moved by hand is no longer where its primitives put it, so the weights are not rebuilt from
  primitives; instead, where the move changes which bone a vertex lies nearest to, the weights are
  shifted from the bone it left to the bone it joined. The nearest bone is taken among the *affected*
  joints only (the moved ones and their parents), each owning the segments from it to its children
  (a joint without children owns a stub continuing its parent's bone by half); the change is
  smoothed over the surface by the template's own heat step (:data:`goatlab.template.rig.BLEND_LENGTH`,
  :data:`~goatlab.template.rig.JOINT_BLEND`), scaled by the share the affected joints held at each
  vertex, and as many of the largest weights are kept as the model's vertices have at most
  (:func:`max_influences`). So
  nothing changes where no vertex changes bone (and nothing at all when no joint moved), the
  template's hand-made partition (the muzzle on the head, the belly joint, the udder's wide blend)
  is kept everywhere else, and the weight boundary between a moved joint and its parent follows the
  joint.

Pose blend shapes (``posedirs``), when a model has them, are kept as they are: they were learnt for
the old joints and are only approximately right for moved ones.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Generic, TypeVar

import numpy as np
import trimesh

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError
from goatlab.io.atomic import next_version_path
from goatlab.model.model_file import ModelData, save_model
from goatlab.template.rig import BLEND_LENGTH, JOINT_BLEND, MAX_INFLUENCES, joint_regressor, keep_largest
from goatlab.template.rig import _heat_operator as heat_operator  # the template's own blend (private there)

# The largest error allowed between a moved joint and the rebuilt regressor's reproduction of it.
REGRESSOR_TOLERANCE = 1e-3
# Smallest weight shift that counts: rows of vertices whose weights would move less stay as they were.
WEIGHT_CHANGE_FLOOR = 1e-3

State = TypeVar("State")


def rest_joints(model: ModelData) -> np.ndarray:
    """(J, 3) rest joints of the template (mean shape), metres: ``J_regressor @ v_template``."""
    return model.J_regressor.astype(np.float64) @ model.v_template.astype(np.float64)


def moved_joints(model: ModelData, joints: np.ndarray, within_m: float = tol.UNIT) -> np.ndarray:
    """(M,) indices of the joints whose new position (``joints`` (J, 3), metres) differs from the model's."""
    joints = _check_shape(model, joints)
    return np.flatnonzero(np.linalg.norm(joints - rest_joints(model), axis=1) > within_m)


def _check_shape(model: ModelData, joints: np.ndarray) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (model.num_joints, 3):
        raise GoatlabInputError(f"joints must be ({model.num_joints}, 3), got {joints.shape}")
    if not np.isfinite(joints).all():
        raise GoatlabInputError("joint positions have NaN or infinite values")
    return joints


def template_mesh(model: ModelData) -> trimesh.Trimesh:
    """The template surface (rest pose, mean shape) as a trimesh, for :func:`rebind`'s ``mesh``."""
    return trimesh.Trimesh(model.v_template.astype(np.float64), model.f, process=False)


def rebind_regressor(model: ModelData, joints: np.ndarray, mesh: trimesh.Trimesh | None = None) -> np.ndarray:
    """The joint regressor with the moved joints' rows rebuilt for their new positions.

    Args:
        model: the model.
        joints: (J, 3) new rest joints, metres (the template's frame, mean shape).
        mesh: the template surface, if the caller keeps one (its ray intersector is reused).

    Returns:
        (J, N) float32 regressor whose product with ``v_template`` gives ``joints``.

    Raises:
        GoatlabInputError: a moved joint outside the body (the regressor writes a joint as a mean of
            the surface around it, which only exists inside).
    """
    joints = _check_shape(model, joints)
    moved = moved_joints(model, joints)
    reg = model.J_regressor.copy()
    if len(moved) == 0:
        return reg
    mesh = template_mesh(model) if mesh is None else mesh
    names = [str(model.joint_names[j]) for j in moved]
    inside = mesh.contains(joints[moved])
    if not inside.all():
        bad = [n for n, ok in zip(names, inside) if not ok]
        raise GoatlabInputError(f"joints outside the body: {', '.join(bad)} (a joint must lie inside the surface)")
    rows = joint_regressor(mesh, joints[moved])
    error = np.linalg.norm(rows @ mesh.vertices - joints[moved], axis=1)
    if (error > REGRESSOR_TOLERANCE).any():
        bad = [f"{n} ({e * 1e3:.1f} mm)" for n, e in zip(names, error) if e > REGRESSOR_TOLERANCE]
        raise GoatlabInputError(f"the surface around {', '.join(bad)} cannot express the joint; move it deeper inside")
    reg[moved] = rows.astype(reg.dtype)
    return reg


def bone_segments(joints: np.ndarray, parents: np.ndarray, owners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bone segments owned by some joints.

    Joint ``a`` owns the segments from it to each of its children; a joint without children owns a
    stub continuing its parent's bone by half its length.

    Args:
        joints: (J, 3) joint positions, metres.
        parents: (J,) parent indices, -1 for the root.
        owners: (A,) the joints whose segments are wanted.

    Returns:
        (S, 2, 3) segment end points and (S,) their owner's position in ``owners``.
    """
    segments, owner = [], []
    for k, a in enumerate(owners):
        children = np.flatnonzero(parents == a)
        if len(children):
            ends = joints[children]
        elif parents[a] >= 0:
            ends = (joints[a] + 0.5 * (joints[a] - joints[parents[a]]))[None]
        else:
            ends = joints[a][None]
        for end in ends:
            segments.append((joints[a], end))
            owner.append(k)
    return np.array(segments, dtype=np.float64).reshape(-1, 2, 3), np.array(owner, dtype=np.int64)


def _point_segment_distances(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(P, S) distances from points (P, 3) to segments (S, 2, 3)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    length2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
    t = np.clip(((points[:, None, :] - a[None]) * ab[None]).sum(axis=2) / length2, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2)


def _nearest_owner(points: np.ndarray, joints: np.ndarray, parents: np.ndarray, owners: np.ndarray) -> np.ndarray:
    """(P, A) one-hot: which of ``owners`` owns the bone segment nearest each point."""
    segments, owner = bone_segments(joints, parents, owners)
    nearest = owner[np.argmin(_point_segment_distances(points, segments), axis=1)]
    return np.eye(len(owners))[nearest]


def rebind_weights(model: ModelData, joints: np.ndarray) -> np.ndarray:
    """Skinning weights for moved rest joints (see the module docstring for the method).

    Args:
        model: the model (its weights are the starting point).
        joints: (J, 3) new rest joints, metres.

    Returns:
        (N, J) weights (the model's dtype), rows summing to 1, at most :func:`max_influences`
        non-zero per row; rows of vertices the move does not concern are ``model.weights``' own.
    """
    joints = _check_shape(model, joints)
    moved = moved_joints(model, joints)
    weights = model.weights.astype(np.float64)
    if len(moved) == 0:
        return model.weights.copy()
    parents = model.parents
    affected = np.array(sorted(set(moved.tolist()) | {int(parents[j]) for j in moved if parents[j] >= 0}))
    vertices = model.v_template.astype(np.float64)
    change = _nearest_owner(vertices, joints, parents, affected) - _nearest_owner(
        vertices, rest_joints(model), parents, affected
    )
    blends = [JOINT_BLEND.get(str(model.joint_names[j]), BLEND_LENGTH) for j in affected]
    for blend in sorted(set(blends)):
        cols = [k for k, b in enumerate(blends) if b == blend]
        change[:, cols] = heat_operator(vertices, model.f, blend)(change[:, cols])
    share = weights[:, affected].sum(axis=1)
    shift = share[:, None] * change
    # The heat step's tail reaches every vertex; below a thousandth a shift is not a change.
    rows = np.flatnonzero(np.abs(shift).max(axis=1) > WEIGHT_CHANGE_FLOOR)
    local = np.maximum(weights[np.ix_(rows, affected)] + shift[rows], 0.0)
    total = local.sum(axis=1)
    local *= np.divide(share[rows], total, out=np.zeros_like(total), where=total > 0)[:, None]
    changed = weights[rows]
    changed[:, affected] = local
    out = model.weights.copy()
    out[rows] = keep_largest(changed, max_influences(model)).astype(out.dtype)
    return out


def max_influences(model: ModelData) -> int:
    """The most non-zero weights a vertex of ``model`` has, at least :data:`MAX_INFLUENCES` (the
    template keeps 4 on its base mesh; Loop subdivision mixes them into up to 8 on the fine mesh)."""
    return max(MAX_INFLUENCES, int((model.weights > 0).sum(axis=1).max()))


def rebind(
    model: ModelData, joints: np.ndarray, weights: bool = True, mesh: trimesh.Trimesh | None = None
) -> ModelData:
    """A copy of ``model`` rigged for new rest joints.

    Args:
        model: the model.
        joints: (J, 3) new rest joints of the template, metres.
        weights: also recompute the skinning weights (:func:`rebind_weights`); without it only the
            regressor changes (fast: a live preview of a moved joint as a pivot).
        mesh: the template surface as a trimesh, if the caller keeps one (see :func:`rebind_regressor`).

    Returns:
        The new :class:`~goatlab.model.model_file.ModelData` (the input is not changed).

    Raises:
        GoatlabInputError: wrong shape, NaN, or a moved joint outside the body.
    """
    regressor = rebind_regressor(model, joints, mesh)
    new_weights = rebind_weights(model, joints) if weights else model.weights.copy()
    return dataclasses.replace(model, J_regressor=regressor, weights=new_weights, extras=dict(model.extras))


def rest_position(
    model: ModelData, joint: int, posed: np.ndarray, transforms: np.ndarray, betas: np.ndarray
) -> np.ndarray:
    """Where a joint shown at ``posed`` in a posed, shaped goat lies in the template's rest pose.

    A joint is carried by its parent's skinning transform (``posed = G_parent @ rest``; the root by
    its own), so its shaped rest position is ``G^-1 @ posed``; the shape's displacement of the joint
    (its regressor row applied to the shape blend shapes) is then taken off.

    Args:
        model: the model the goat was posed with.
        joint: the joint's index.
        posed: (3,) its position in the posed goat, metres (no global scale or translation).
        transforms: (J, 4, 4) the pose's skinning transforms (``GoatOutput.transforms[0]``).
        betas: (K',) the goat's shape coefficients.

    Returns:
        (3,) the joint's rest position on the mean shape, metres (what :func:`rebind` takes).
    """
    parent = int(model.parents[joint])
    g = np.asarray(transforms[parent if parent >= 0 else joint], dtype=np.float64)
    shaped = np.linalg.solve(g[:3, :3], np.asarray(posed, dtype=np.float64) - g[:3, 3])
    betas = np.asarray(betas, dtype=np.float64)
    displacement = np.einsum("nck,k->nc", model.shapedirs[:, :, : len(betas)].astype(np.float64), betas)
    return shaped - model.J_regressor[joint].astype(np.float64) @ displacement


def save_versioned(model: ModelData, in_use: str | os.PathLike) -> Path:
    """Save ``model`` beside the model file ``in_use`` under :func:`next_version_path`; the file in use
    is never overwritten."""
    return save_model(model, next_version_path(in_use))


class EditHistory(Generic[State]):
    """An editor's undo and redo, as editors have them: each edit records the state before it
    (:meth:`record`), which clears what could be redone; :meth:`undo` and :meth:`redo` trade the
    state shown for the one before or after it. At most ``steps`` edits are kept to undo."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self._undo: list[State] = []
        self._redo: list[State] = []

    def record(self, before: State) -> None:
        """An edit is being made; ``before`` is the state it changes."""
        self._undo.append(before)
        del self._undo[: -self.steps]
        self._redo.clear()

    def undo(self, now: State) -> State | None:
        """The state before the last edit (``now`` kept for :meth:`redo`); None with nothing to undo."""
        return self._trade(self._undo, self._redo, now)

    def redo(self, now: State) -> State | None:
        """The state the last undo took back (``now`` kept to undo); None with nothing to redo."""
        return self._trade(self._redo, self._undo, now)

    @staticmethod
    def _trade(source: list[State], target: list[State], now: State) -> State | None:
        if not source:
            return None
        target.append(now)
        return source.pop()

    @property
    def counts(self) -> tuple[int, int]:
        """(edits that can be undone, edits that can be redone)."""
        return len(self._undo), len(self._redo)
