"""The fit folder: what ``register`` and ``fit-rgbd`` write.

A fit folder holds::

    fit.json   {"format": "goatlab.fit/1", "betas": [K], "pose": [[3] x J], "transl": [3], "scale": s,
                "metrics": {...}, "timings_s": {...}, "measurements": {goatlab.measurements/1} | null,
                "quality": {...}, "source": {"scan": path, "goat_id": str | null, "frame_id": str | null},
                "stages": [{<a stage, goatlab.fit.stages>, "run": {"iterations": n, "converged": bool,
                            "seconds": s, "loss": last, "terms": {term: last weighted value},
                            "history": [loss of each iteration]}}]}
               ("stages" is optional: fits written before it have none)
               optional too: "shape_space": the model's shape-space id (ModelData.shape_space_id: whose
               space the betas are in), "shape_cov": [[K+1 x K+1]] the posterior covariance of (betas, log
               scale) (a single-view fit's Laplace approximation; the betas in that space's
               standard-normal units, the scale as its natural log; registrations give none)
               and, for a single-view fit with a detail stage, "detail": [M] the coefficients of the
               model's detail basis (goatlab.model.detail_basis: smooth mirrored fields along the
               template's normals, 1 cm RMS over the trunk, neck and upper legs each); the rest
               surface is then the model's at the betas plus that displacement (absent: none)
    posed.ply  the fitted mesh in the input's frame, metres
    rest.ply   the same goat returned to the standing rest pose (inverse LBS), on the model's topology,
               metres, in the model's canonical frame (+X to the head, +Z up)

``fit.json`` is written last, so a folder counts as finished (:func:`is_complete`) only once the
meshes are in place; rewriting a folder first takes its old ``fit.json`` away.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from goatlab.io.atomic import atomic_write_text, previous_version_path
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format, read_json
from goatlab.io.meshes import check_goat_sized, load_mesh, save_mesh
from goatlab.measure.measurements import Measurements
from goatlab.model.model_file import ModelData

FIT_FORMAT = "goatlab.fit/1"
FIT_JSON, POSED_PLY, REST_PLY = "fit.json", "posed.ply", "rest.ply"


@dataclasses.dataclass(frozen=True)
class FitSource:
    """What was fitted: the scan (or frame folder) and, when known, which goat and frame it shows."""

    scan: str
    goat_id: str | None = None
    frame_id: str | None = None


@dataclasses.dataclass
class FitResult:
    """The content of ``fit.json``: model parameters, how well and how fast the fit went, measurements.

    ``pose`` is axis-angle (radians) per joint relative to its parent, joint 0 the global orientation;
    the posed mesh is ``scale * LBS(betas, pose) + transl`` (see :class:`goatlab.model.GoatModel`).
    """

    betas: np.ndarray  # (K,) shape coefficients, standard normal under the model's prior
    pose: np.ndarray  # (J, 3) axis-angle, radians
    transl: np.ndarray  # (3,) metres
    scale: float
    source: FitSource
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)  # scan_to_mesh, mesh_to_scan, chamfer (mm), ...
    timings_s: dict[str, float] = dataclasses.field(default_factory=dict)  # seconds per stage
    measurements: Measurements | None = None  # of rest.ply, millimetres
    quality: dict[str, Any] = dataclasses.field(default_factory=dict)  # flags and figures of merit
    stages: list[dict[str, Any]] | None = None  # the stages run, each with its "run" (None: not recorded)
    shape_space: str | None = None  # ModelData.shape_space_id of the model fitted (None: not recorded)
    shape_cov: np.ndarray | None = None  # (K + 1, K + 1) posterior covariance of (betas, log scale) (None: none)
    detail: np.ndarray | None = None  # (M,) detail coefficients (goatlab.model.detail_basis); None: none

    def to_json_dict(self) -> dict[str, Any]:
        """The ``fit.json`` content."""
        return {
            "format": FIT_FORMAT,
            "betas": np.asarray(self.betas, dtype=float).tolist(),
            "pose": np.asarray(self.pose, dtype=float).tolist(),
            "transl": np.asarray(self.transl, dtype=float).tolist(),
            "scale": float(self.scale),
            "metrics": _plain(self.metrics),
            "timings_s": _plain(self.timings_s),
            "measurements": None if self.measurements is None else _plain(self.measurements.to_json_dict()),
            "quality": _plain(self.quality),
            "source": dataclasses.asdict(self.source),
            **({} if self.stages is None else {"stages": _plain(self.stages)}),
            **({} if self.shape_space is None else {"shape_space": self.shape_space}),
            **({} if self.shape_cov is None else {"shape_cov": np.asarray(self.shape_cov, dtype=float).tolist()}),
            **({} if self.detail is None else {"detail": np.asarray(self.detail, dtype=float).tolist()}),
        }

    @classmethod
    def from_json_dict(cls, data: Any, source: str = "fit.json") -> FitResult:
        """Read :meth:`to_json_dict`'s content back.

        Raises:
            GoatlabInputError: naming ``source``, for another format tag, a missing field or a
                malformed array.
        """
        data = check_format(data, FIT_FORMAT, source)
        missing = [k for k in ("betas", "pose", "transl", "scale", "source") if k not in data]
        if missing:
            raise GoatlabInputError(f"{source}: fit lacks the fields {', '.join(missing)}")
        src = data["source"]
        if not isinstance(src, dict) or not isinstance(src.get("scan"), str):
            raise GoatlabInputError(f"{source}: 'source' must be an object with a string 'scan'")
        for key in ("goat_id", "frame_id"):
            if src.get(key) is not None and not isinstance(src[key], str):
                raise GoatlabInputError(f"{source}: source.{key} must be a string or null")
        for key in ("metrics", "timings_s", "quality"):
            if not isinstance(data.get(key, {}), dict):
                raise GoatlabInputError(f"{source}: {key!r} must be an object")
        stages = data.get("stages")
        if stages is not None and not (isinstance(stages, list) and all(isinstance(s, dict) for s in stages)):
            raise GoatlabInputError(f"{source}: 'stages' must be a list of stage objects")
        scale = data["scale"]
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
            raise GoatlabInputError(f"{source}: 'scale' must be a positive number, got {scale!r}")
        m = data.get("measurements")
        betas = _array(data["betas"], (-1,), "betas", source)
        space = data.get("shape_space")
        if space is not None and not isinstance(space, str):
            raise GoatlabInputError(f"{source}: 'shape_space' must be a string or absent")
        cov = None if data.get("shape_cov") is None else _array(data["shape_cov"], (len(betas) + 1, len(betas) + 1),
                                                                "shape_cov", source)  # fmt: skip
        if cov is not None and not np.allclose(cov, cov.T, atol=1e-9 * max(1.0, float(np.abs(cov).max()))):
            raise GoatlabInputError(f"{source}: 'shape_cov' must be symmetric")
        return cls(
            betas=betas,
            pose=_array(data["pose"], (-1, 3), "pose", source),
            transl=_array(data["transl"], (3,), "transl", source),
            scale=float(scale),
            source=FitSource(src["scan"], src.get("goat_id"), src.get("frame_id")),
            metrics=dict(data.get("metrics", {})),
            timings_s=dict(data.get("timings_s", {})),
            measurements=None if m is None else Measurements.from_json_dict(m, f"{source}: measurements"),
            quality=dict(data.get("quality", {})),
            stages=None if stages is None else [dict(s) for s in stages],
            shape_space=space,
            shape_cov=cov,
            detail=None if data.get("detail") is None else _array(data["detail"], (-1,), "detail", source),
        )


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays (at any depth of dicts and lists) as Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value.tolist() if isinstance(value, (np.generic, np.ndarray)) else value


def _array(value: Any, shape: tuple[int, ...], name: str, source: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (-1: any length)."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise GoatlabInputError(f"{source}: {name!r} must be an array of numbers") from None
    if a.ndim != len(shape) or any(s not in (-1, n) for s, n in zip(shape, a.shape)):
        want = " x ".join("n" if s == -1 else str(s) for s in shape)
        raise GoatlabInputError(f"{source}: {name!r} must be {want}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise GoatlabInputError(f"{source}: {name!r} has NaN or infinite values")
    return a


def write_fit_dir(
    out_dir: str | os.PathLike,
    result: FitResult,
    posed_vertices: np.ndarray,
    rest_vertices: np.ndarray,
    faces: np.ndarray,
    keep_previous: bool = True,
) -> Path:
    """Write a fit folder: ``posed.ply``, ``rest.ply``, then ``fit.json``, each file atomically.

    An existing ``fit.json`` is taken away first (kept as ``fit.prev.json`` with ``keep_previous``,
    like the meshes), so the folder never looks finished while it mixes old and new files.

    Args:
        out_dir: the fit folder (created if needed).
        result: the fit.
        posed_vertices: (N, 3) metres, the fitted mesh in the input's frame.
        rest_vertices: (N, 3) metres, the same goat in the rest pose, model frame.
        faces: (F, 3) int, the model's faces.
        keep_previous: keep replaced files as ``<stem>.prev<suffix>``.

    Returns:
        The folder.
    """
    out = Path(out_dir)
    posed, rest = np.asarray(posed_vertices), np.asarray(rest_vertices)
    if posed.shape != rest.shape:
        raise ValueError(f"{out}: posed {posed.shape} and rest {rest.shape} vertices differ in shape")
    text = json.dumps(result.to_json_dict(), indent=1) + "\n"  # before touching the folder: it may fail
    out.mkdir(parents=True, exist_ok=True)
    fit_json = out / FIT_JSON
    if fit_json.exists():
        if keep_previous:
            os.replace(fit_json, previous_version_path(fit_json))
        else:
            fit_json.unlink()
    save_mesh(out / POSED_PLY, posed, faces, keep_previous)
    save_mesh(out / REST_PLY, rest, faces, keep_previous)
    atomic_write_text(fit_json, text, keep_previous=False)
    return out


def read_fit_dir(path: str | os.PathLike) -> FitResult:
    """Read a fit folder's ``fit.json`` (the meshes must be there too).

    Raises:
        GoatlabInputError: a missing path, a file instead of a folder, a folder without ``fit.json``
            (not a fit, or an unfinished one), invalid JSON, a foreign format, missing meshes.
    """
    p = Path(path)
    if not p.exists():
        raise GoatlabInputError(f"{p}: fit folder not found")
    if not p.is_dir():
        raise GoatlabInputError(f"{p}: not a fit folder (a fit is a folder of {FIT_JSON}, {POSED_PLY}, {REST_PLY})")
    fit_json = p / FIT_JSON
    if not fit_json.is_file():
        if (p / REST_PLY).exists() or (p / POSED_PLY).exists():
            raise GoatlabInputError(f"{p}: unfinished fit (meshes but no {FIT_JSON}; run it again)")
        raise GoatlabInputError(f"{p}: not a fit folder (no {FIT_JSON} in it)")
    result = FitResult.from_json_dict(read_json(fit_json), str(fit_json))
    for name in (POSED_PLY, REST_PLY):
        if not (p / name).is_file():
            raise GoatlabInputError(f"{p}: incomplete fit folder (no {name})")
    return result


def is_complete(out_dir: str | os.PathLike) -> bool:
    """Whether ``out_dir`` holds a finished fit: a valid ``fit.json`` (written last) and both meshes."""
    try:
        read_fit_dir(out_dir)
    except GoatlabInputError:
        return False
    return all((Path(out_dir) / n).stat().st_size > 0 for n in (POSED_PLY, REST_PLY))


def find_fit_dirs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Fit folders among ``paths``: each a fit folder itself or a folder searched recursively for them.

    Hidden folders (names starting with ``.``, such as a batch's temporary ones) are not searched.
    Returns them sorted within each given path, without duplicates.

    Raises:
        GoatlabInputError: a path that does not exist or is not a folder, or one that holds no fit.
    """
    found: dict[Path, None] = {}
    for path in paths:
        p = Path(path)
        if not p.is_dir():
            problem = "not a folder" if p.exists() else "folder not found"
            raise GoatlabInputError(f"{p}: {problem} (expected fit folders)")
        if (p / FIT_JSON).is_file():
            found[p] = None
            continue
        inside = sorted(
            f.parent for f in p.rglob(FIT_JSON)
            if not any(part.startswith(".") for part in f.relative_to(p).parts[:-1])
        )  # fmt: skip
        if not inside:
            raise GoatlabInputError(f"{p}: no fit folders in it (no {FIT_JSON} found)")
        found.update(dict.fromkeys(inside))
    return list(found)


def read_rest_vertices(fit_dir: str | os.PathLike, model: ModelData) -> np.ndarray:
    """The rest-pose vertices (N, 3) metres of a fit folder, checked against ``model``'s topology.

    Raises:
        GoatlabInputError: ``rest.ply`` missing or unreadable, or of another topology than ``model``.
    """
    rest = Path(fit_dir) / REST_PLY
    mesh = load_mesh(rest, units="m")
    check_goat_sized(mesh.vertices, rest, "m")
    if mesh.vertices.shape != model.v_template.shape or not np.array_equal(mesh.faces, model.f):
        raise GoatlabInputError(
            f"{rest}: not the base model's topology ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces; "
            f"the model has {model.num_vertices} and {len(model.f)}); fit it with that model or pass its --model"
        )
    return np.asarray(mesh.vertices, dtype=np.float64)


def fit_goat_id(fit_dir: str | os.PathLike, result: FitResult) -> str:
    """The goat a fit shows: ``source.goat_id``, else the fit folder's name (the fit is its own goat)."""
    return result.source.goat_id or Path(fit_dir).resolve().name

