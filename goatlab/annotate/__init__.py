"""Landmark annotation of scans as plain Python: scan lists with progress, an undoable session that
autosaves, ray picking, per-scan locks, the reference picture of each landmark, every annotator's
set of a scan kept apart, and reviewers' sign-off.

The ``goatlab ui annotate`` browser app only wires its widgets to these; everything here is testable
without a browser. The names are imported on first use (:mod:`goatlab.lazy`).
"""

from goatlab.lazy import lazy_names

_WHERE = {
    "AnnotatorSet": "annotators", "annotator_names": "annotators", "annotator_sets": "annotators",
    "load_annotator_set": "annotators", "ScanStatus": "dataset", "annotators_folder_for": "dataset",
    "check_annotator_name": "dataset", "find_scans": "dataset", "landmarks_path_for": "dataset",
    "list_scans": "dataset", "scan_status": "dataset", "ScanLock": "lock", "ScanLockedError": "lock",
    "nearest_to_ray": "picking", "pick": "picking", "ray_mesh_hit": "picking", "LANDMARK_REGIONS": "reference",
    "landmark_label": "reference", "landmark_region": "reference", "reference_pictures": "reference",
    "check_complete": "review", "sign_off": "review", "Scan": "scan", "load_scan": "scan",
    "AnnotationSession": "session", "Change": "history", "ConcurrentEditError": "saved_set", "Proposer": "session",
}  # fmt: skip
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
