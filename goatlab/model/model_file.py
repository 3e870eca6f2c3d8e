"""The model file (``*.npz``): SMPL/SMAL field names plus goatlab's own, read and written exactly.

Fields, N vertices, F faces, J joints, K shape components (metres, the model frame):
``v_template (N,3)``, ``f (F,3)``, ``shapedirs (N,3,K)``, ``J_regressor (J,N)``, ``weights (N,J)``,
``kintree_table (2,J)`` (row 0 parents, -1 for the root; row 1 joint ids), ``joint_names (J,)``,
``shape_std (K,)``, ``landmark_names/landmark_faces/landmark_bary``, ``keypoint_names/keypoint_faces/
keypoint_bary`` (measurement keypoints), ``part_labels (N,)`` with ``part_names``, ``format``, and
optionally ``posedirs (N,3,9(J-1))`` and the breed priors ``breed_names (B,)``, ``breed_mean (B,K)``,
``breed_cov (B,K,K)`` (each breed's mean and covariance of the shape coefficients, in the space's own
standard-normal units; the population prior is N(0, I)). Any other array is kept in ``extras`` and
written back.

Files are written deterministically (fixed zip timestamps), so the same model gives the same bytes,
and atomically, keeping the previous version. Reading checks every field's kind, shape, finite
values and index ranges, and that the mean shape is goat-sized in metres.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from goatlab.io.atomic import atomic_write, next_version_path
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format
from goatlab.io.paths import check_output_file
from goatlab.model.lbs import surface_points

MODEL_FORMAT = "goatlab.model/1"

_FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


@dataclasses.dataclass
class ModelData:
    """Plain numpy arrays of a goat model (metres; frame +Z up, +X to the head, +Y to the left).

    ``shapedirs[:, :, k]`` is principal direction k scaled by its standard deviation
    ``shape_std[k]`` (metres, RMS over vertices), so shape coefficients ``betas`` are standard normal.
    """

    v_template: np.ndarray  # (N, 3) float
    f: np.ndarray  # (F, 3) int
    shapedirs: np.ndarray  # (N, 3, K) float
    J_regressor: np.ndarray  # (J, N) float
    weights: np.ndarray  # (N, J) float
    kintree_table: np.ndarray  # (2, J) int
    joint_names: np.ndarray  # (J,) str
    shape_std: np.ndarray  # (K,) float
    landmark_names: np.ndarray  # (L,) str
    landmark_faces: np.ndarray  # (L,) int
    landmark_bary: np.ndarray  # (L, 3) float
    keypoint_names: np.ndarray  # (P,) str
    keypoint_faces: np.ndarray  # (P,) int
    keypoint_bary: np.ndarray  # (P, 3) float
    part_labels: np.ndarray  # (N,) int, index into part_names
    part_names: np.ndarray  # (Q,) str
    posedirs: np.ndarray | None = None  # (N, 3, 9 (J - 1)) float
    breed_names: np.ndarray | None = None  # (B,) str: the breeds with a shape prior of their own
    breed_mean: np.ndarray | None = None  # (B, K) float: each breed's mean shape coefficients
    breed_cov: np.ndarray | None = None  # (B, K, K) float: their covariance (symmetric positive definite)
    extras: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def parents(self) -> np.ndarray:
        """(J,) parent index of each joint, -1 for the root."""
        return self.kintree_table[0].astype(np.int64)

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.J_regressor.shape[0])

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    def shape_space_id(self) -> str:
        """The shape space's identity: 16 hex digits of the SHA-256 of the template, the faces and the
        shape directions (float64 / int64 bytes). Two models of one id give the same betas the same
        rest shape; a fit records it (``fit.json``'s ``shape_space``) so that a later fit can tell
        whether a record's betas are in its own space (:mod:`goatlab.herd.goat_prior`)."""
        h = hashlib.sha256()
        for a in (self.v_template.astype(np.float64), self.f.astype(np.int64), self.shapedirs.astype(np.float64)):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    @property
    def rig_template(self) -> np.ndarray:
        """(N, 3) metres: the surface the rig was built on (the template's mean body plan, which the
        synthetic goats are morphed from); ``v_template`` itself where the model keeps no other
        (``extras["rig_template"]``, written where a learned space's mean replaced the template)."""
        return self.extras.get("rig_template", self.v_template)

    @property
    def breeds(self) -> tuple[str, ...]:
        """The breeds this model holds a shape prior of (empty without breed priors)."""
        return () if self.breed_names is None else tuple(str(b) for b in self.breed_names)

    def breed_prior(self, breed: str, source: str = "model") -> tuple[np.ndarray, np.ndarray]:
        """(K,) mean and (K, K) covariance of ``breed``'s shape coefficients.

        Raises:
            GoatlabInputError: one line naming ``source``: an unknown breed (listing the known ones),
                or a model without breed priors.
        """
        if not self.breeds:
            raise GoatlabInputError(f"{source}: the model holds no breed priors (goatlab model add-breeds adds them)")
        if breed not in self.breeds:
            raise GoatlabInputError(f"{source}: unknown breed {breed!r}; the model knows {', '.join(self.breeds)}")
        i = self.breeds.index(breed)
        return self.breed_mean[i].astype(np.float64), self.breed_cov[i].astype(np.float64)

    def landmark_positions(self, vertices: np.ndarray) -> np.ndarray:
        """(L, 3) the annotation landmarks on a mesh (N, 3) of this model's topology."""
        return surface_points(vertices, self.f, self.landmark_faces, self.landmark_bary)

    def keypoint_positions(self, vertices: np.ndarray) -> np.ndarray:
        """(P, 3) the measurement keypoints on a mesh (N, 3) of this model's topology."""
        return surface_points(vertices, self.f, self.keypoint_faces, self.keypoint_bary)

    def validate(self, source: str = "model") -> None:
        """Check kinds, shapes, finite values, index ranges and invariants of every field; raise
        :class:`GoatlabInputError` naming ``source`` and the field."""

        def need(cond: bool, what: str) -> None:
            if not cond:
                raise GoatlabInputError(f"{source}: invalid goat model: {what}")

        arrays = self.to_arrays()
        for name, kind in _FIELD_KINDS.items():
            if name not in arrays:
                continue
            a = np.asarray(arrays[name])
            need(a.dtype.kind in _KIND_CODES[kind], f"{name} must hold {kind} values, not {a.dtype}")
            if kind == "float":
                need(bool(np.isfinite(a).all()), f"{name} has NaN or infinite values")
        need(self.v_template.ndim == 2 and self.v_template.shape[1] == 3 and len(self.v_template) > 0,
             "v_template must be (N, 3) and non-empty")  # fmt: skip
        n = self.v_template.shape[0]
        need(self.joint_names.ndim == 1 and len(self.joint_names) > 0, "joint_names must be (J,) and non-empty")
        j = len(self.joint_names)
        extent, (lo, hi) = float(np.ptp(self.v_template, axis=0).max()), MODEL_EXTENT_M
        need(lo <= extent <= hi, f"v_template is {extent:.4g} across: a goat in metres is {lo}-{hi} (wrong units?)")
        need(self.f.ndim == 2 and self.f.shape[1] == 3 and len(self.f) > 0, "f must be (F, 3) and non-empty")
        need(int(self.f.min()) >= 0 and int(self.f.max()) < n, "f refers to missing vertices")
        need(self.shapedirs.ndim == 3 and self.shapedirs.shape[:2] == (n, 3), f"shapedirs must be ({n}, 3, K)")
        need(self.shape_std.shape == (self.shapedirs.shape[2],), "shape_std must be (K,)")
        need(self.J_regressor.shape == (j, n), f"J_regressor must be ({j}, {n})")
        need(self.weights.shape == (n, j), f"weights must be ({n}, {j})")
        need(bool(np.allclose(self.weights.sum(1), 1.0, atol=1e-4)), "skinning weights must sum to 1 per vertex")
        need(self.kintree_table.shape == (2, j), f"kintree_table must be (2, {j})")
        parents = self.parents
        need(parents[0] == -1 and all(0 <= p < i for i, p in enumerate(parents[1:], 1)),
             "kintree_table parents must precede their children, with the root first")  # fmt: skip
        for kind in ("landmark", "keypoint"):
            names, faces, bary = (getattr(self, f"{kind}_{x}") for x in ("names", "faces", "bary"))
            need(names.ndim == 1 and faces.shape == (len(names),) and bary.shape == (len(names), 3),
                 f"{kind}_names, {kind}_faces and {kind}_bary must be (L,), (L,) and (L, 3)")  # fmt: skip
            need(len(faces) == 0 or (faces.min() >= 0 and faces.max() < len(self.f)), f"{kind}_faces out of range")
            need(bool(np.allclose(bary.sum(1), 1.0, atol=1e-4)), f"{kind}_bary rows must sum to 1")
        need(self.part_labels.shape == (n,), f"part_labels must be ({n},)")
        need(self.part_names.ndim == 1 and len(self.part_names) > 0, "part_names must be (Q,) and non-empty")
        need(int(self.part_labels.min()) >= 0 and int(self.part_labels.max()) < len(self.part_names),
             "part_labels out of range of part_names")  # fmt: skip
        need(self.kintree_table.shape == (2, j) and np.array_equal(self.kintree_table[1], np.arange(j)),
             f"kintree_table must be (2, {j}) with joint ids 0..{j - 1} in row 1")  # fmt: skip
        if self.posedirs is not None:
            need(self.posedirs.shape == (n, 3, 9 * (j - 1)), f"posedirs must be ({n}, 3, {9 * (j - 1)})")
        priors = [getattr(self, name) is None for name in _BREED_FIELDS]
        need(all(priors) or not any(priors), "breed_names, breed_mean and breed_cov go together")
        if self.breed_names is not None:
            b, k = len(self.breed_names), self.shapedirs.shape[2]
            need(self.breed_names.ndim == 1 and b > 0 and len(set(self.breeds)) == b, "breed_names must be (B,), unique")
            need(self.breed_mean.shape == (b, k), f"breed_mean must be ({b}, {k})")
            need(self.breed_cov.shape == (b, k, k), f"breed_cov must be ({b}, {k}, {k})")
            cov = self.breed_cov.astype(np.float64)
            need(bool(np.allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-9)) and bool((np.linalg.eigvalsh(cov) > 0).all()),
                 "breed_cov must be symmetric positive definite")  # fmt: skip

    def to_arrays(self) -> dict[str, np.ndarray]:
        """All fields as a flat dict of arrays, as stored in the file."""
        out = {k.name: getattr(self, k.name) for k in dataclasses.fields(self) if k.name not in _OPTIONAL}
        out.update({name: getattr(self, name) for name in _OPTIONAL[1:] if getattr(self, name) is not None})
        out.update(self.extras)
        out["format"] = np.array(MODEL_FORMAT)
        return out


_BREED_FIELDS = ("breed_names", "breed_mean", "breed_cov")
_OPTIONAL = ("extras", "posedirs", *_BREED_FIELDS)
_REQUIRED = [f.name for f in dataclasses.fields(ModelData) if f.name not in _OPTIONAL]

# The kind of value each field holds (extras are the writer's own and only round-tripped).
_FIELD_KINDS = {
    "v_template": "float", "shapedirs": "float", "J_regressor": "float", "weights": "float", "shape_std": "float",
    "landmark_bary": "float", "keypoint_bary": "float", "posedirs": "float", "breed_mean": "float", "breed_cov": "float",
    "f": "integer", "kintree_table": "integer", "landmark_faces": "integer", "keypoint_faces": "integer",
    "part_labels": "integer",
    "joint_names": "text", "landmark_names": "text", "keypoint_names": "text", "part_names": "text", "breed_names": "text",
}  # fmt: skip
_KIND_CODES = {"float": "f", "integer": "iu", "text": "U"}
# The largest extent of a goat's rest mesh, metres (a kid to a big buck, with margin): a model in
# millimetres or kilometres is refused, not measured.
MODEL_EXTENT_M = (0.3, 3.0)


def model_output_path(path: str | os.PathLike, in_use: str | os.PathLike | None, versioned: bool = False) -> Path:
    """Where a new model file may be saved: checked before any work.

    Args:
        path: the file asked for (``.npz``).
        in_use: the model file in use (an input of the work): never overwritten.
        versioned: when ``path`` exists, save beside it under the next version number
            (:func:`goatlab.io.atomic.next_version_path`) instead of replacing it (the replaced file
            would be kept as ``.prev.npz``).

    Raises:
        GoatlabInputError: not ``.npz``, the model in use, or a path that cannot be written.
    """
    p = check_output_file(path, (".npz",))
    if in_use is not None and p.resolve() == Path(in_use).resolve():
        raise GoatlabInputError(f"{p}: refusing to overwrite the model in use (an input)")
    return next_version_path(p) if versioned and p.exists() else p


def save_model(model: ModelData, path: str | os.PathLike, keep_previous: bool = True) -> Path:
    """Write ``model`` to ``path`` (a ``.npz``), atomically and deterministically."""
    model.validate(str(path))
    arrays = model.to_arrays()

    def write(f: io.BufferedIOBase) -> None:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(arrays):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_FIXED_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(arrays[name]), allow_pickle=False)
                zf.writestr(info, buf.getvalue())

    return atomic_write(path, write, keep_previous)


def load_model(path: str | os.PathLike) -> ModelData:
    """Read a model file; raise :class:`GoatlabInputError` for a missing, foreign or broken file."""
    p = Path(path)
    if not p.is_file():
        raise GoatlabInputError(f"{p}: {'a folder, not a model file' if p.is_dir() else 'model file not found'}")
    try:
        loaded = np.load(p, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an archive of fields")
        with loaded as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        reason = " ".join(str(e).split()) or type(e).__name__
        raise GoatlabInputError(f"{p}: not a readable .npz model file ({reason})") from None
    tag = arrays.pop("format", None)
    check_format({"format": str(tag) if tag is not None and tag.dtype.kind == "U" and tag.ndim == 0 else None},
                 MODEL_FORMAT, p)  # fmt: skip
    missing = [k for k in _REQUIRED if k not in arrays]
    if missing:
        raise GoatlabInputError(f"{p}: goat model lacks the fields {', '.join(missing)}")
    fields = {k: arrays.pop(k) for k in _REQUIRED}
    optional = {name: arrays.pop(name, None) for name in _OPTIONAL[1:]}
    model = ModelData(**fields, **optional, extras=arrays)
    model.validate(str(p))
    return model
