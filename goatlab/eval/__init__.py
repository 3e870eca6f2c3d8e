"""Evaluation: surface distances, scan completeness and measurement errors (see :mod:`goatlab.eval.metrics`);
a single-view fit against its frame (:mod:`goatlab.eval.frame_metrics`, not imported here)."""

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
