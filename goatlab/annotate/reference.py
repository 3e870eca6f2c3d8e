"""What an annotator is shown about a landmark: its body region and a reference picture.

The picture is the template goat (``goatlab.model.DEFAULT_MODEL_PATH`` unless told otherwise) with the
landmark marked, seen from the view of :data:`REFERENCE_VIEWS` that faces it best: the one whose
direction is closest to the surface normal there among those from which the point is not hidden.
Pictures are rendered headless (:func:`goatlab.render.render`), cropped to the goat, and cached
under :func:`default_cache_dir` by model file content, so each is drawn once per model.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from goatlab.io.atomic import atomic_write_bytes
from goatlab.model import DEFAULT_MODEL_PATH, ModelData, load_model
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.render import VIEWS, Overlay, render

# The 32 landmarks grouped by body region (skeleton.py lists the names in this order).
_REGIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("head", ("nose", "eye_l", "eye_r", "ear_base_l", "ear_base_r", "poll")),
    ("neck", ("throat",)),
    ("thorax", ("withers", "brisket", "shoulder_point_l", "shoulder_point_r")),
    ("fore limbs", ("elbow_l", "elbow_r", "carpus_l", "carpus_r", "fore_hoof_l", "fore_hoof_r")),
    ("abdomen, udder", ("mid_back", "teat_l", "teat_r")),
    ("pelvis", ("sacrum", "hip_l", "hip_r", "pin_l", "pin_r")),
    ("tail", ("tail_base",)),
    ("hind limbs", ("stifle_l", "stifle_r", "hock_l", "hock_r", "hind_hoof_l", "hind_hoof_r")),
)
LANDMARK_REGIONS: dict[str, str] = {name: region for region, names in _REGIONS for name in names}
assert tuple(LANDMARK_REGIONS) == LANDMARK_NAMES

# Bump when the pictures' look changes, so old cached pictures are not reused.
_PICTURE_STYLE = "1"
# The render's size (pixels); cropped to the goat, a picture is about 330 x 290.
RENDER_SIZE = (900, 700)
# Views offered: all of goatlab.render's but "top", which flattens the topline landmarks (withers,
# back, sacrum) into a silhouette; the three-quarter views show them on the body's outline.
REFERENCE_VIEWS: tuple[str, ...] = tuple(k for k in VIEWS if k != "top")


def landmark_region(name: str) -> str:
    """The body region of an annotation landmark (``"fore limbs"`` for ``elbow_l``)."""
    return LANDMARK_REGIONS[name]


def landmark_label(name: str) -> str:
    """A reader's name: ``"elbow (left)"`` for ``elbow_l`` (left and right are the goat's own)."""
    side = {"_l": " (left)", "_r": " (right)"}.get(name[-2:], "")
    base = name[:-2] if side else name
    return base.replace("_", " ") + side


def reference_views(model: ModelData) -> dict[str, str]:
    """For each landmark of ``model``, the one of :data:`REFERENCE_VIEWS` that shows it best.

    Each view is scored by the cosine between its direction and the template's surface normal at the
    landmark; views from which a ray toward the camera meets the body again are left out.
    """
    mesh = trimesh.Trimesh(model.v_template, model.f, process=False)
    points = model.landmark_positions(model.v_template)
    normals = mesh.face_normals[model.landmark_faces]
    keys = list(REFERENCE_VIEWS)
    dirs = np.array([VIEWS[k][0] for k in keys], dtype=np.float64)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.repeat(points + 2e-3 * normals, len(keys), axis=0)  # (L V, 3), landmark-major
    hidden = mesh.ray.intersects_any(origins, np.tile(dirs, (len(points), 1))).reshape(len(points), len(keys))
    cosine = normals @ dirs.T
    score = np.where(hidden & ~hidden.all(axis=1, keepdims=True), -np.inf, cosine)
    return {str(n): keys[int(k)] for n, k in zip(model.landmark_names, np.argmax(score, axis=1))}


def default_cache_dir() -> Path:
    """``$GOATLAB_CACHE``, else ``$XDG_CACHE_HOME/goatlab``, else ``~/.cache/goatlab``."""
    if os.environ.get("GOATLAB_CACHE"):
        return Path(os.environ["GOATLAB_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "goatlab"


def _crop(png: bytes, margin: int = 10) -> bytes:
    """The PNG cropped to its non-white pixels plus ``margin``."""
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    a = np.asarray(image)
    ink = (a < 245).any(axis=2)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    if len(rows):
        box = (max(cols[0] - margin, 0), max(rows[0] - margin, 0),
               min(cols[-1] + margin + 1, a.shape[1]), min(rows[-1] + margin + 1, a.shape[0]))  # fmt: skip
        image = image.crop(box)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def reference_pictures(
    model_path: str | os.PathLike = DEFAULT_MODEL_PATH,
    names: Sequence[str] = LANDMARK_NAMES,
    cache_dir: str | os.PathLike | None = None,
) -> dict[str, Path]:
    """The reference picture of each landmark, rendering those not cached yet.

    Args:
        model_path: the model whose template is drawn.
        names: landmarks wanted.
        cache_dir: the cache (default :func:`default_cache_dir`); pictures go under
            ``reference/<model hash>/``.

    Returns:
        name -> PNG path (the template with the landmark as a red dot).
    """
    digest = hashlib.sha256(Path(model_path).read_bytes()).hexdigest()[:16]
    folder = Path(cache_dir or default_cache_dir()) / "reference" / f"{digest}-{_PICTURE_STYLE}"
    paths = {n: folder / f"{n}.png" for n in names}
    todo = [n for n in names if not paths[n].is_file()]
    if not todo:
        return paths
    model = load_model(model_path)
    positions = dict(zip(model.landmark_names, model.landmark_positions(model.v_template)))
    views = reference_views(model)
    folder.mkdir(parents=True, exist_ok=True)
    for name in todo:
        tmp = folder / f".{name}.{os.getpid()}.render.png"
        overlay = Overlay(points=positions[name][None], point_color="red")
        render(model.v_template, model.f, tmp, view=views[name], overlays=[overlay],
               size=RENDER_SIZE, ground=False)  # fmt: skip
        atomic_write_bytes(paths[name], _crop(tmp.read_bytes()), keep_previous=False)
        tmp.unlink()
    return paths
