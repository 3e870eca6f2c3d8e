"""Measuring what users hand to ``goatlab measure``: a model-topology mesh, a fit folder, or any mesh
with its landmarks file.

- A mesh with the model's topology (a rest-pose mesh the model produced, or a fit's ``rest.ply``)
  takes its measurement keypoints from the model's ``keypoint_faces`` / ``keypoint_bary``.
- Any other mesh needs its 32 landmarks; the keypoints then come from the landmarks and the surface.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.landmark_formats import read_landmark_file
from goatlab.io.meshes import check_goat_sized, load_mesh
from goatlab.measure.measurements import Measurements, measure_from_keypoints, measure_from_landmarks
from goatlab.model.model_file import ModelData


def model_keypoints(model: ModelData, vertices: np.ndarray) -> dict[str, np.ndarray]:
    """Measurement keypoints (name -> (3,) metres) on a mesh (N, 3) of the model's topology."""
    return {str(n): p for n, p in zip(model.keypoint_names, model.keypoint_positions(vertices))}


def measure_model_mesh(model: ModelData, vertices: np.ndarray, ground_z: float | None = None) -> Measurements:
    """The six measurements of a rest-pose mesh (N, 3) metres with the model's topology."""
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), model.f, process=False)
    return measure_from_keypoints(mesh, model_keypoints(model, mesh.vertices), ground_z)


def _has_model_topology(mesh: trimesh.Trimesh, model: ModelData) -> bool:
    return mesh.vertices.shape == model.v_template.shape and np.array_equal(mesh.faces, model.f)


def measure_path(
    path: str | os.PathLike,
    model: ModelData,
    landmarks: str | os.PathLike | None = None,
    units: str | None = None,
) -> tuple[Measurements, str]:
    """Measure a mesh file or a fit folder.

    Args:
        path: a mesh file (rest pose, canonical frame) or a fit folder holding ``rest.ply``.
        model: the model whose topology and keypoints apply to model-topology meshes.
        landmarks: a ``*.landmarks.json`` or ``.pp`` file for a mesh of any other topology.
        units: the mesh's units ("m" or "mm"); None to detect them.

    Returns:
        The measurements and how they were taken (``"model keypoints"`` or ``"landmarks"``).

    Raises:
        GoatlabInputError: a missing file, a fit folder without ``rest.ply``, or a foreign mesh
            without landmarks.
    """
    from goatlab.fit.fit_dir import REST_PLY, read_fit_dir

    p = Path(path)
    if p.is_dir():
        if not (p / REST_PLY).is_file():
            raise GoatlabInputError(f"{p}: not a fit folder (no {REST_PLY} in it)")
        read_fit_dir(p)  # a finished, readable fit: an unfinished or damaged one is not measured
        p = p / REST_PLY
    mesh = load_mesh(p, units)
    check_goat_sized(mesh.vertices, p, units)
    if landmarks is not None:
        points = read_landmark_file(landmarks).in_units("m").placed_positions()
        with naming(p, landmarks):
            return measure_from_landmarks(mesh, points), "landmarks"
    if _has_model_topology(mesh, model):
        with naming(p):
            return measure_from_keypoints(mesh, model_keypoints(model, mesh.vertices)), "model keypoints"
    raise GoatlabInputError(
        f"{p}: the mesh ({len(mesh.vertices)} vertices) does not have the model's topology "
        f"({model.num_vertices} vertices); give its landmarks with --landmarks"
    )
