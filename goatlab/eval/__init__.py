"""Evaluation: surface distances, scan completeness and measurement errors (see :mod:`goatlab.eval.metrics`)."""

from goatlab.eval.metrics import (
    accuracy_stats,
    chamfer,
    completeness,
    measurement_errors,
    mesh_to_scan,
    nearest_distances,
    scan_to_mesh,
    self_intersecting_faces,
)

__all__ = [
    "accuracy_stats", "chamfer", "completeness", "measurement_errors", "mesh_to_scan", "nearest_distances",
    "scan_to_mesh", "self_intersecting_faces",
]  # fmt: skip
