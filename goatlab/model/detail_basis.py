"""The detail basis: smooth, left-right symmetric scalar fields on the template, each moving the rest
surface along its normals; what a single-view fit's ``detail`` stage adds to the shape space
(:data:`goatlab.fit.stages.RGBD_STAGES`).

The fields are the smoothest eigenfunctions of the template's cotangent Laplacian on the *detail
region* (trunk, neck, upper legs: :data:`DETAIL_JOINTS` and :data:`DETAIL_PARTS`), zero on the rest
of the mesh (Dirichlet: the head, horns, ears, tail, udder, teats, lower legs and hooves never move,
and each field falls to zero at the region's edge). They are symmetric by construction: a field's
values are free on the left half (``y >= 0``) and the right half reads them at its mirrored position
(inverse-distance weights of the nearest left vertices: the template's vertices are not mirror
pairs), and the eigenproblem is solved in that space (Rayleigh-Ritz), so the far side of a goat
mirrors the side a camera sees.

Each field is scaled to an area-weighted RMS of 1 cm over the region, and they are orthogonal there:
the displacement's mean square over the region is ``sum(c_i^2)`` cm^2 for coefficients ``c``, and
its mean squared gradient is ``sum(lambda_i c_i^2)`` (``lambda_i``, 1/m^2, the eigenvalues), the
two quantities the fit's detail priors weigh (:func:`goatlab.fit.priors.detail_terms`). Built in
about half a second on the 14,394-vertex template and kept by the model
(:attr:`goatlab.model.goat_model.GoatModel.detail_dirs`), not stored in the model file.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree

from goatlab import tolerances as tol
from goatlab.model.model_file import ModelData

DETAIL_MODES = 64  # fields in the basis
FIELD_RMS_M = 0.01  # each field's area-weighted RMS over the region (one coefficient: 1 cm)
# The region a detail field may move: vertices of these parts whose strongest skinning weight is one
# of these joints (the trunk, the neck below the head, the shoulder blades, upper arms and thighs).
DETAIL_PARTS = ("body", "neck", "fore_legs", "hind_legs")
DETAIL_JOINTS = ("pelvis", "spine_lumbar", "spine_thoracic", "withers", "belly", "neck_base", "neck_mid",
                 "scapula_l", "scapula_r", "shoulder_l", "shoulder_r", "hip_l", "hip_r")  # fmt: skip
MIRROR_NEIGHBOURS = 4  # left vertices a right vertex reads its mirrored value from


@dataclasses.dataclass(frozen=True)
class DetailBasis:
    """Smooth symmetric fields along the template's normals (see the module's docstring).

    Attributes:
        fields: (N, M) float, metres of normal displacement per unit coefficient; zero off the region.
        eigenvalues: (M,) float, 1/m^2, ascending: each field's mean squared gradient over its mean square.
        region: (N,) bool, the vertices a field may move.
        normals: (N, 3) float, unit: the template's rest-pose vertex normals, the fields' direction.
    """

    fields: np.ndarray
    eigenvalues: np.ndarray
    region: np.ndarray
    normals: np.ndarray

    @property
    def modes(self) -> int:
        return int(self.fields.shape[1])

    def displacement(self, coefficients: np.ndarray) -> np.ndarray:
        """(N, 3) metres: the rest-pose displacement of (M,) coefficients."""
        return (self.fields @ np.asarray(coefficients, dtype=np.float64))[:, None] * self.normals


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """The cotangent Laplacian (N, N) (positive semi-definite, rows sum to 0) of a mesh (N, 3)
    metres with faces (F, 3), and its lumped mass (N,) m^2 (a third of each adjacent face's area)."""
    n = len(vertices)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = faces[:, k], faces[:, (k + 1) % 3], faces[:, (k + 2) % 3]
        a, b = vertices[i] - vertices[o], vertices[j] - vertices[o]
        cot = (a * b).sum(axis=1) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1), tol.DEGENERATE)
        rows += [i, j]
        cols += [j, i]
        vals += [0.5 * cot, 0.5 * cot]
    w = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w
    e1, e2 = vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    mass = np.bincount(faces.ravel(), np.repeat(area / 3, 3), minlength=n)
    return lap.tocsr(), mass


def detail_region(data: ModelData) -> np.ndarray:
    """(N,) bool: the vertices of :data:`DETAIL_PARTS` whose strongest skinning weight is one of
    :data:`DETAIL_JOINTS` (empty for a rig without those names)."""
    joints = [str(n) for n in data.joint_names]
    parts = [str(n) for n in data.part_names]
    ok_joints = [joints.index(n) for n in DETAIL_JOINTS if n in joints]
    ok_parts = [parts.index(n) for n in DETAIL_PARTS if n in parts]
    dominant = np.asarray(data.weights).argmax(axis=1)
    return np.isin(dominant, ok_joints) & np.isin(np.asarray(data.part_labels), ok_parts)


def mirror_map(vertices: np.ndarray, region: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """The symmetric fields of the region as values on its left half: ``E`` (N, H) such that ``E @ g``
    is the field whose left-half values are ``g`` (H,) and whose right half reads them at each
    vertex's mirror image (``y -> -y``, inverse-distance weights of :data:`MIRROR_NEIGHBOURS` left
    vertices, vertices off the region weighing zero); and the left region's vertex ids (H,)."""
    left = vertices[:, 1] >= 0
    free = np.flatnonzero(left & region)
    column = np.full(len(vertices), -1)
    column[free] = np.arange(len(free))
    left_ids = np.flatnonzero(left)
    rows, cols, vals = list(free), list(range(len(free))), [1.0] * len(free)
    right = np.flatnonzero(~left & region)
    dist, near = cKDTree(vertices[left_ids]).query(vertices[right] * [1.0, -1.0, 1.0], k=MIRROR_NEIGHBOURS, workers=1)
    w = 1.0 / np.maximum(dist, tol.DEGENERATE)
    w /= w.sum(axis=1, keepdims=True)
    col = column[left_ids[near]]  # (R, k), -1 off the region (those weigh zero: the field is 0 there)
    keep = col >= 0
    rows += list(np.repeat(right, MIRROR_NEIGHBOURS)[keep.ravel()])
    cols += list(col[keep])
    vals += list(w[keep])
    e = sp.coo_matrix((vals, (rows, cols)), shape=(len(vertices), len(free))).tocsr()
    return e, free


def build_detail_basis(data: ModelData, modes: int = DETAIL_MODES) -> DetailBasis:
    """The detail basis of a model's template (see the module's docstring): ``modes`` fields, or
    none (M = 0) when the region has too few vertices for them (a rig without the goat's names).

    Raises:
        ValueError: ``modes`` below 0.
    """
    if modes < 0:
        raise ValueError(f"modes must be 0 or more, got {modes}")
    v = np.asarray(data.v_template, dtype=np.float64)
    f = np.asarray(data.f, dtype=np.int64)
    normals = vertex_normals(v, f)
    region = detail_region(data)
    e, free = mirror_map(v, region)
    if len(free) < 4 * modes + 10 or modes == 0:
        return DetailBasis(np.zeros((len(v), 0)), np.zeros(0), region, normals)
    lap, mass = cotangent_laplacian(v, f)
    a = (e.T @ lap @ e).tocsc()
    b = (e.T @ sp.diags(mass) @ e).tocsc()
    # Shift-invert about 0: the Dirichlet problem has no zero eigenvalue, the smoothest modes are
    # the largest of the inverse. A fixed start vector keeps the basis the same run to run.
    v0 = np.ones(a.shape[0])
    eigenvalues, g = sla.eigsh(a, k=modes, M=b, sigma=0.0, which="LM", v0=v0)
    order = np.argsort(eigenvalues)
    eigenvalues, g = eigenvalues[order], g[:, order]
    fields = e @ g  # (N, M), orthonormal in the area-weighted product over the whole mesh (g^T B g = I)
    region_area = float(mass[region].sum())
    fields *= FIELD_RMS_M * np.sqrt(region_area)
    # A fixed sign (the largest value positive): an eigenvector's sign is arbitrary.
    flip = np.abs(fields.max(axis=0)) < np.abs(fields.min(axis=0))
    fields[:, flip] *= -1
    return DetailBasis(fields, eigenvalues, region, normals)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N, 3) unit area-weighted vertex normals of a mesh (N, 3) with faces (F, 3); (0, 1, 0) for
    vertices in no non-degenerate face."""
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(normals, faces[:, c], face_n)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.where(length > 0, normals / np.where(length > 0, length, 1.0), [0.0, 1.0, 0.0])
