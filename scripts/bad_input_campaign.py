"""A bad-input campaign for the ``goatlab`` command: run it over many broken inputs, classify each outcome.

The README promises that bad input (a missing or broken file, NaN coordinates, an unknown landmark,
a file that is not a goatlab model, a bad output path ...) ends with ONE line on stderr that names
the offending file, exit status 2, no traceback, nothing left behind, and that the refusal comes
before the work. This script checks that promise, case by case. It is a report, not a test: it
always exits 0.

Run it from the repository root with the project's interpreter::

    .venv/bin/python scripts/bad_input_campaign.py                # everything (274 cases, about 20-40 min on 2 cores)
    .venv/bin/python scripts/bad_input_campaign.py --only info:                     # the cases whose name contains "info:"
    .venv/bin/python scripts/bad_input_campaign.py --only landmarks --keep          # keep the temporary folder
    .venv/bin/python scripts/bad_input_campaign.py --json /tmp/campaign.json        # also write every result as JSON
    .venv/bin/python scripts/bad_input_campaign.py --list                           # list the case names, run nothing

Each case is a row of the table ``CASES`` (built by ``build_cases``): a name ``command:fault``, and a
small builder that writes the bad input into the case's own folder and returns the command line
(``Run``): the ``goatlab`` arguments, the path the refusal must name (its basename is looked for in
stderr; None for pure argument faults) and a timeout. Cases run one at a time, as subprocesses
(``<python> -m goatlab.cli ...``, in their own process group, killed at the timeout), with the case
folder as working directory, so that nothing is written into the repository. Everything generated
lives under one ``tempfile.mkdtemp`` folder, removed at the end unless ``--keep``.

Shared inputs are built once, only when a selected case needs them: the shipped model's arrays
(``goatlab/data/goat_model.npz``, mutated one field at a time and saved with ``np.savez_compressed``),
and a real fit folder made by ``goatlab register`` of the sample scan (about 15-40 s), whose copies
are mutated.

Classes (the first that applies, in this order):

- ``skipped``            the case could not be run here (e.g. a read-only folder while running as root,
                         where permission bits are not enforced; a missing third-party file);
- ``harness_error``      building the case's input failed: a bug of this script (shown, never hidden);
- ``traceback``          stderr contains "Traceback";
- ``crashed``            the process died of a signal (segfault ...) without a traceback;
- ``timeout``            it ran past the case's timeout (default 60 s; a refusal must come before work);
- ``exit0_on_bad_input`` exit status 0 (for the few inputs marked ``accept``, or controls, 0 is the right answer);
- ``control_failed``     a control case (good input, checks the harness itself) did not exit 0;
- ``no_file_named``      a refusal whose stderr lacks the basename of the path the case declares;
- ``multi_line``         a refusal with more than one non-empty stderr line;
- ``left_files``         a refusal after which the case folder (inputs and output location) holds new
                         files or folders, or files changed in size or time, that it did not have before;
- ``clean``              otherwise.

Every result also lists all the flags that apply (``flags`` in the JSON), not just the first.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHIPPED_MODEL = REPO / "goatlab" / "data" / "goat_model.npz"
SAMPLE_FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
SAMPLE_SCAN = SAMPLE_FRAME / "scan.ply"
SAMPLE_LANDMARKS = SAMPLE_FRAME / "scan.landmarks.json"
# measure's landmark cases use the true (closed, posed) mesh and its landmarks: the fused scan has holes
# at the girth plane, so measuring it fails even with good landmarks
GT_MESH = SAMPLE_FRAME / "gt" / "mesh.ply"
GT_LANDMARKS = SAMPLE_FRAME / "gt" / "landmarks.json"
SAMPLE_VIEW = SAMPLE_FRAME / "views" / "left"
SAMPLE_SEQUENCE = REPO / "sample_data" / "sequence"
RECORDING = REPO.parent / "shared" / "data" / "azure_kinect_pyk4a_recording" / "recording.mkv"

DEFAULT_TIMEOUT_S = 60.0
FIT_TIMEOUT_S = 90.0  # cases that may run a real fit (register ~15-40 s, fit-rgbd ~15-30 s on 2 shared cores)
TEMPLATE_TIMEOUT_S = 30.0  # the template build takes ~2.5 min: a refusal must come long before

# Small workloads for the output-path faults of the synthetic-data commands, so that a refusal that
# comes only after the work still shows its message within the timeout (wall seconds show the delay).
SYNTH_SMALL = ["--goats", "1", "--frames", "1", "--views", "1", "--categories", "standing", "--no-fusion"]
SYNTH_VIEW_SMALL = ["--frames", "1", "--no-meshes"]

CLASSES = ("skipped", "harness_error", "traceback", "crashed", "timeout", "exit0_on_bad_input", "control_failed",
           "no_file_named", "multi_line", "left_files", "clean")  # fmt: skip


class AssetError(RuntimeError):
    """A shared input could not be made (the dependent cases are skipped with this reason)."""


# --------------------------------------------------------------------------------------------------
# Cases


@dataclasses.dataclass
class Run:
    """What a case runs: ``goatlab`` arguments and what the refusal must look like."""

    args: list[str]
    named: Path | str | tuple | None  # the offending path (or alternatives); its basename must appear in stderr (None: argument fault)
    timeout: float = DEFAULT_TIMEOUT_S
    accept: bool = False  # exit 0 is a right answer too (a readable input, e.g. a mesh in mm with detected units)
    control: bool = False  # good input: it must exit 0 (checks the harness and the shared inputs)


@dataclasses.dataclass
class Case:
    name: str  # "command:fault"
    build: Callable[[Ctx], Run]
    note: str = ""

    @property
    def command(self) -> str:
        return self.name.split(":", 1)[0]


@dataclasses.dataclass
class Result:
    name: str
    command: str
    cls: str
    flags: list[str]
    argv: list[str]
    named: str | None
    rc: int | None
    wall_s: float
    timeout_s: float
    stdout: str
    stderr: str
    left: list[str]
    skip_reason: str = ""
    note: str = ""

    @property
    def headline(self) -> str:
        """The first non-empty stderr line; for a traceback, its last line (the exception)."""
        if self.cls in ("skipped", "harness_error"):
            return f"({self.cls}: {self.skip_reason})"
        lines = [ln.strip() for ln in self.stderr.splitlines() if ln.strip()]
        if "Traceback" in self.stderr:
            block = self.stderr[self.stderr.rindex("Traceback"):].splitlines()[1:]
            # the exception line is the first one after the frames that is not indented
            exc = next((ln for ln in block if ln.strip() and not ln[0].isspace()), block[-1] if block else "?")
            return "!" + exc.strip()
        if self.cls == "timeout":
            return f"(killed after {self.timeout_s:.0f} s) " + (lines[0] if lines else "")
        if not lines:
            return "(no stderr)" + (f" stdout: {self.stdout.strip().splitlines()[-1]}" if self.stdout.strip() else "")
        return lines[0]


# --------------------------------------------------------------------------------------------------
# Writers of bad inputs (numpy only, plus cv2 for PNGs)


def ply_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """An ASCII PLY of ``vertices`` (N, 3) and ``faces`` (F, 3), values written as given (NaN too)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")  # fmt: skip
    body = io.StringIO()
    np.savetxt(body, v, fmt="%.9g")
    if len(f):
        np.savetxt(body, np.column_stack([np.full(len(f), 3), f]), fmt="%d")
    return head + body.getvalue()


def box_mesh(size=(1.0, 0.3, 0.8)) -> tuple[np.ndarray, np.ndarray]:
    """A closed box of goat size (metres): a foreign mesh without the model's topology."""
    sx, sy, sz = size
    v = np.array([[x, y, z] for x in (0, sx) for y in (-sy / 2, sy / 2) for z in (0, sz)], dtype=float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # fmt: skip
    return v, f


def pp_text(points: list[dict], root: str = "PickedPoints") -> str:
    """A MeshLab PickPoints file; each point a dict of XML attributes."""
    rows = "\n".join(" <point " + " ".join(f'{k}="{v}"' for k, v in p.items()) + "/>" for p in points)
    return (f"<!DOCTYPE PickedPoints>\n<{root}>\n <DocumentData>\n  <DataFileName name=\"scan.ply\"/>\n"
            f" </DocumentData>\n{rows}\n</{root}>\n")  # fmt: skip


def flip_in_deflate_stream(npz: Path, member: str, count: int = 3) -> None:
    """XOR ``count`` bytes in the middle of one member's compressed data (inside the deflate stream)."""
    with zipfile.ZipFile(npz) as zf:
        info = zf.getinfo(member)
    data = bytearray(npz.read_bytes())
    h = info.header_offset
    name_len, extra_len = struct.unpack("<HH", data[h + 26 : h + 30])
    start = h + 30 + name_len + extra_len
    mid = start + info.compress_size // 2
    for i in range(count):
        data[mid + 7 * i] ^= 0xFF
    npz.write_bytes(bytes(data))


def png_bytes(image: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", image)
    assert ok
    return buf.tobytes()


# --------------------------------------------------------------------------------------------------
# Shared inputs and the per-case folder


class Assets:
    """Inputs shared by many cases, made once and only when first needed."""

    def __init__(self, root: Path, python: str) -> None:
        self.root, self.python = root, python
        self._model: dict[str, np.ndarray] | None = None
        self._fit: Path | AssetError | None = None

    @property
    def model(self) -> dict[str, np.ndarray]:
        """The shipped model's arrays (copies may be changed freely)."""
        if self._model is None:
            with np.load(SHIPPED_MODEL, allow_pickle=False) as z:
                self._model = {k: z[k] for k in z.files}
        return {k: v.copy() for k, v in self._model.items()}

    @property
    def base_fit(self) -> Path:
        """A real fit folder: ``goatlab register`` of the sample scan (about 15-40 s)."""
        if self._fit is None:
            out = self.root / "assets" / "base_fit"
            print(f"  (making the base fit folder: goatlab register {SAMPLE_SCAN.relative_to(REPO)} ...)", flush=True)
            t0 = time.perf_counter()
            p = subprocess.run([self.python, "-m", "goatlab.cli", "register", str(SAMPLE_SCAN), "--out", str(out)],
                               capture_output=True, text=True, timeout=600, cwd=self.root)  # fmt: skip
            if p.returncode != 0 or not (out / "fit.json").is_file():
                tail = (p.stderr.strip().splitlines() or ["no stderr"])[-1]
                self._fit = AssetError(f"could not make the base fit folder (rc {p.returncode}: {tail})")
            else:
                print(f"  (base fit folder made in {time.perf_counter() - t0:.0f} s)", flush=True)
                self._fit = out
        if isinstance(self._fit, AssetError):
            raise self._fit
        return self._fit


class Ctx:
    """A case's own folder (``<tmp>/c<index>``) and helpers that write inputs into it."""

    def __init__(self, assets: Assets, folder: Path) -> None:
        self.assets, self.dir = assets, folder
        self.skip: str | None = None
        folder.mkdir(parents=True)

    def path(self, rel: str) -> Path:
        p = self.dir / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def out(self, rel: str = "out") -> Path:
        """An output path that does not exist yet (its parent does)."""
        return self.path(rel)

    def write(self, rel: str, content: str | bytes) -> Path:
        p = self.path(rel)
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
        return p

    def write_json(self, rel: str, obj) -> Path:
        return self.write(rel, json.dumps(obj, indent=1))

    def copy(self, src: Path, rel: str) -> Path:
        p = self.path(rel)
        (shutil.copytree if src.is_dir() else shutil.copyfile)(src, p)
        return p

    def folder(self, rel: str) -> Path:
        p = self.path(rel)
        p.mkdir(parents=True, exist_ok=True)
        return p

    def readonly_folder(self, rel: str) -> Path:
        """A folder with mode 555; marks the case skipped where permissions are not enforced (root)."""
        p = self.folder(rel)
        p.chmod(0o555)
        if os.access(p, os.W_OK):
            who = "root (euid 0)" if os.geteuid() == 0 else f"uid {os.geteuid()}"
            self.skip = f"running as {who}: permission bits are not enforced, a mode-555 folder is writable"
        return p

    def file_as_parent(self, rel: str = "not_a_folder") -> Path:
        """An output path whose parent is a regular file."""
        return self.write(rel, "I am a file, not a folder\n") / "child_out"

    # models -------------------------------------------------------------------------------------

    def model(self, rel: str, change: Callable[[dict], None] | None = None) -> Path:
        """The shipped model with ``change(arrays)`` applied, saved with ``np.savez_compressed``."""
        arrays = self.assets.model
        if change is not None:
            change(arrays)
        p = self.path(rel)
        with p.open("wb") as fh:  # a file object: savez would append .npz to other suffixes
            np.savez_compressed(fh, **arrays)
        return p

    # meshes -------------------------------------------------------------------------------------

    def mesh(self, rel: str, vertices: np.ndarray, faces: np.ndarray) -> Path:
        return self.write(rel, ply_text(vertices, faces))

    def rest_mesh(self, rel: str, scale: float = 1.0, change: Callable[[np.ndarray], None] | None = None) -> Path:
        """The shipped model's rest mesh (v_template, f), times ``scale``."""
        m = self.assets.model
        v = m["v_template"].astype(np.float64) * scale
        if change is not None:
            change(v)
        return self.mesh(rel, v, m["f"])

    # landmarks ----------------------------------------------------------------------------------

    @staticmethod
    def landmarks_doc(source: Path = SAMPLE_LANDMARKS) -> dict:
        return json.loads(source.read_text())

    def landmarks(self, rel: str, change: Callable[[dict], object] | None = None, source: Path = SAMPLE_LANDMARKS) -> Path:
        """The landmark file ``source`` with ``change(doc)`` applied (in place; its return value is ignored)."""
        doc = self.landmarks_doc(source)
        if change is not None:
            change(doc)
        return self.write(rel, json.dumps(doc, indent=1))

    # fit folders ----------------------------------------------------------------------------------

    def fit(self, rel: str, goat_id: str = "goat_a", change: Callable[[dict], object] | None = None,
            rest_scale: tuple[float, float, float] | None = None) -> Path:  # fmt: skip
        """A copy of the base fit folder; ``source.goat_id`` set, ``change(fit.json doc)`` applied, and
        optionally ``rest.ply`` replaced by the template scaled per axis (another goat's shape)."""
        p = self.copy(self.assets.base_fit, rel)
        doc = json.loads((p / "fit.json").read_text())
        doc["source"]["goat_id"] = goat_id
        if change is not None:
            change(doc)  # in place; the return value is ignored
        (p / "fit.json").write_text(json.dumps(doc, indent=1))
        if rest_scale is not None:
            m = self.assets.model
            (p / "rest.ply").write_text(ply_text(m["v_template"].astype(np.float64) * np.array(rest_scale), m["f"]))
        return p

    def good_fits(self) -> list[Path]:
        """Two more fits of two other goats, so that a shape space can be learned with one bad fit beside."""
        return [self.fit("fit_b", "goat_b", rest_scale=(1.03, 1.0, 0.99)),
                self.fit("fit_c", "goat_c", rest_scale=(0.98, 1.02, 1.03))]  # fmt: skip

    # frames -------------------------------------------------------------------------------------

    def frame(self, rel: str) -> Path:
        """A copy of the sample RGBD frame folder (views/left of goat_000/standing_00)."""
        return self.copy(SAMPLE_VIEW, rel)

    def recording(self) -> Path:
        if not RECORDING.is_file():
            raise AssetError(f"{RECORDING} is not here (third-party data)")
        return RECORDING


# --------------------------------------------------------------------------------------------------
# The table of cases


def _set(key: str, value) -> Callable[[dict], None]:
    def change(a: dict) -> None:
        a[key] = value(a) if callable(value) else value

    return change


def _drop(key: str) -> Callable[[dict], None]:
    return lambda a: a.pop(key)


def _nan_at(key: str, value: float = np.nan) -> Callable[[dict], None]:
    def change(a: dict) -> None:
        arr = a[key].copy()
        arr.flat[arr.size // 3] = value
        a[key] = arr

    return change


REQUIRED_MODEL_FIELDS = ("v_template", "f", "shapedirs", "J_regressor", "weights", "kintree_table", "joint_names",
                         "shape_std", "landmark_names", "landmark_faces", "landmark_bary", "keypoint_names",
                         "keypoint_faces", "keypoint_bary", "part_labels", "part_names")  # fmt: skip


def model_faults() -> dict[str, Callable[[Ctx], Path]]:
    """Bad model files, by name: each writes one into the case folder and returns its path."""
    faults: dict[str, Callable[[Ctx], Path]] = {
        "missing": lambda c: c.dir / "no_such_model.npz",
        "empty_file": lambda c: c.write("empty_model.npz", b""),
        "directory": lambda c: c.folder("folder_model.npz"),
        "npz_without_arrays": lambda c: _savez_nothing(c.path("nothing_model.npz")),
    }
    for frac in (0.01, 0.10, 0.50, 0.90):
        name = f"truncated_{int(frac * 100):02d}pct"
        faults[name] = lambda c, frac=frac, name=name: c.write(f"model_{name}.npz",
                                                               SHIPPED_MODEL.read_bytes()[: int(frac * SHIPPED_MODEL.stat().st_size)])  # fmt: skip
    for member in ("v_template", "shapedirs", "f"):
        faults[f"byteflip_{member}"] = lambda c, member=member: _flipped(c, member)
    faults.update({
        "format_newer": lambda c: c.model("model_format_newer.npz", _set("format", np.array("goatlab.model/2"))),
        "format_foreign": lambda c: c.model("model_format_smpl.npz", _set("format", np.array("smpl"))),
        "format_missing": lambda c: c.model("model_format_missing.npz", _drop("format")),
    })  # fmt: skip
    for field in REQUIRED_MODEL_FIELDS:
        faults[f"without_{field}"] = lambda c, field=field: c.model(f"model_without_{field}.npz", _drop(field))
    faults.update({
        "shapedirs_2d": lambda c: c.model("model_shapedirs_2d.npz", _set("shapedirs", lambda a: a["shapedirs"].reshape(len(a["shapedirs"]), -1))),
        "shapedirs_object_dtype": lambda c: c.model("model_shapedirs_object.npz", _set("shapedirs", lambda a: np.array([a["shapedirs"], None], dtype=object))),
        "v_template_string": lambda c: c.model("model_v_template_string.npz", _set("v_template", lambda a: a["v_template"].astype(str))),
        "v_template_scalar": lambda c: c.model("model_v_template_scalar.npz", _set("v_template", np.array(1.5))),
        "v_template_int": lambda c: c.model("model_v_template_int.npz", _set("v_template", lambda a: a["v_template"].astype(np.int64))),
        "f_float": lambda c: c.model("model_f_float.npz", _set("f", lambda a: a["f"].astype(np.float64))),
        "f_out_of_range": lambda c: c.model("model_f_out_of_range.npz", _set_flat("f", lambda a: len(a["v_template"]))),
        "f_negative": lambda c: c.model("model_f_negative.npz", _set_flat("f", lambda a: -1)),
        "landmark_faces_float": lambda c: c.model("model_landmark_faces_float.npz", _set("landmark_faces", lambda a: a["landmark_faces"].astype(np.float64))),
        "landmark_faces_out_of_range": lambda c: c.model("model_landmark_faces_oor.npz", _set_flat("landmark_faces", lambda a: len(a["f"]))),
        "keypoint_faces_float": lambda c: c.model("model_keypoint_faces_float.npz", _set("keypoint_faces", lambda a: a["keypoint_faces"].astype(np.float64))),
        "keypoint_faces_negative": lambda c: c.model("model_keypoint_faces_negative.npz", _set_flat("keypoint_faces", lambda a: -5)),
        "nan_v_template": lambda c: c.model("model_nan_v_template.npz", _nan_at("v_template")),
        "nan_shapedirs": lambda c: c.model("model_nan_shapedirs.npz", _nan_at("shapedirs")),
        "nan_J_regressor": lambda c: c.model("model_nan_J_regressor.npz", _nan_at("J_regressor")),
        "nan_weights": lambda c: c.model("model_nan_weights.npz", _nan_at("weights")),
        "nan_landmark_bary": lambda c: c.model("model_nan_landmark_bary.npz", _nan_at("landmark_bary")),
        "weights_unnormalised": lambda c: c.model("model_weights_x2.npz", _set("weights", lambda a: a["weights"] * 2)),
        "kintree_cycle": lambda c: c.model("model_kintree_cycle.npz", _kintree_cycle),
        "kintree_float": lambda c: c.model("model_kintree_float.npz", _set("kintree_table", lambda a: a["kintree_table"].astype(np.float64))),
        "joint_names_int": lambda c: c.model("model_joint_names_int.npz", _set("joint_names", lambda a: np.arange(len(a["joint_names"])))),
        "part_labels_out_of_range": lambda c: c.model("model_part_labels_oor.npz", _set("part_labels", lambda a: a["part_labels"].astype(np.int64) + 100)),
        "shape_std_wrong_length": lambda c: c.model("model_shape_std_short.npz", _set("shape_std", lambda a: a["shape_std"][:3])),
        "posedirs_wrong_shape": lambda c: c.model("model_posedirs_bad.npz", _set("posedirs", np.zeros((5, 3, 2), np.float32))),
    })  # fmt: skip
    return faults


def _savez_nothing(p: Path) -> Path:
    with p.open("wb") as fh:
        np.savez(fh)
    return p


def _zip_of_text(p: Path) -> Path:
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("readme.txt", "not an array\n")
    return p


def _flipped(c: Ctx, member: str) -> Path:
    p = c.model(f"model_byteflip_{member}.npz")
    flip_in_deflate_stream(p, f"{member}.npy")
    return p


def _set_flat(key: str, value: Callable[[dict], int]) -> Callable[[dict], None]:
    def change(a: dict) -> None:
        arr = a[key].copy()
        arr.flat[arr.size // 2] = value(a)
        a[key] = arr

    return change


def _kintree_cycle(a: dict) -> None:
    k = a["kintree_table"].copy()
    k[0, 1] = 5  # joint 1's parent comes after it
    a["kintree_table"] = k


# A selection of model faults also given to every other command that takes --model.
CROSS_MODEL_FAULTS = ("missing", "nan_shapedirs")


def landmark_faults(source: Path) -> dict[str, tuple[Callable[[Ctx], Path], str]]:
    """Bad landmark files, by name: a writer and a note. ``L`` is the sample scan's landmark document."""

    def lms(rel, change=None):
        return lambda c: c.landmarks(rel, change, source)

    def entry(name):
        return lambda d: next(e for e in d["landmarks"] if e["name"] == name)

    def set_entry(which, **kw):
        return lambda d: entry(which)(d).update(kw)

    def placed_only(k):
        def change(d):
            n = 0
            for e in d["landmarks"]:
                if e["status"] != "occluded":
                    n += 1
                    if n > k:
                        e.update(status="occluded", position=None)
        return change

    def pp_from_doc(change=None, root="PickedPoints"):
        def write(c, rel):
            pts = [{"x": 0, "y": 0, "z": 0, "active": 0, "name": e["name"]} if e["position"] is None else
                   {"x": e["position"][0], "y": e["position"][1], "z": e["position"][2], "active": 1, "name": e["name"]}
                   for e in c.landmarks_doc(source)["landmarks"]]  # fmt: skip
            if change is not None:
                change(pts)
            return c.write(rel, pp_text(pts, root))
        return write

    return {
        "missing": (lambda c: c.dir / "no_such.landmarks.json", ""),
        "empty_file": (lambda c: c.write("empty.landmarks.json", ""), ""),
        "not_json": (lambda c: c.write("notjson.landmarks.json", "{nose: here, withers: there"), ""),
        "json_list": (lambda c: c.write_json("list.landmarks.json", [1, 2, 3]), "JSON of the wrong shape"),
        "json_points_as_dict": (lambda c: c.write_json("dictshape.landmarks.json",
                                                       {e["name"]: e["position"] for e in c.landmarks_doc(source)["landmarks"]}),
                                "name -> position mapping, no format tag"),  # fmt: skip
        "format_missing": (lms("nofmt.landmarks.json", lambda d: d.pop("format")), ""),
        "no_landmarks_key": (lms("nokey.landmarks.json", lambda d: d.pop("landmarks")), "missing keys"),
        "no_units": (lms("nounits.landmarks.json", lambda d: d.pop("units")), "missing keys"),
        "units_cm": (lms("cm.landmarks.json", lambda d: d.update(units="cm")), ""),
        "entry_without_name": (lms("noname.landmarks.json", lambda d: entry("withers")(d).pop("name")), "missing keys"),
        "entry_without_status": (lms("nostatus.landmarks.json", lambda d: entry("withers")(d).pop("status")), "missing keys"),
        "unknown_status": (lms("status.landmarks.json", set_entry("withers", status="maybe")), ""),
        "unknown_name": (lms("unknown.landmarks.json", set_entry("withers", name="wither_top")), ""),
        "duplicate_name": (lms("dup.landmarks.json", set_entry("eye_r", name="eye_l")), ""),
        "nan_coordinates": (lms("nan.landmarks.json", set_entry("withers", position=[float("nan"), 0.0, 0.7])), ""),
        "position_two_numbers": (lms("two.landmarks.json", set_entry("withers", position=[0.2, 0.0])), ""),
        "empty_list": (lms("emptylist.landmarks.json", lambda d: d.update(landmarks=[])), "no landmarks at all"),
        "all_occluded": (lms("allocc.landmarks.json", placed_only(0)), "no placed landmark"),
        "three_placed": (lms("three.landmarks.json", placed_only(3)), "registration needs at least 4"),
        "lacks_withers_and_shoulders": (lms("lacks.landmarks.json", lambda d: d.update(landmarks=[
            e for e in d["landmarks"] if e["name"] not in ("withers", "shoulder_point_l", "shoulder_point_r")])),
                                        "missing the landmarks the measurements need"),  # fmt: skip
        "mm_values_labelled_m": (lms("mmvalues.landmarks.json", lambda d: [e.update(position=[1000 * x for x in e["position"]])
                                                                        for e in d["landmarks"] if e["position"]]),
                                 "positions 1000x too large for their declared unit"),  # fmt: skip
        "pp_not_xml": (lambda c: c.write("notxml.pp", "nose 0 0 0\nwithers 1 2 3\n"), "a .pp that is not XML"),
        "pp_wrong_root": (lambda c: pp_from_doc(root="Points")(c, "wrongroot.pp"), ""),
        "pp_point_without_name": (lambda c: pp_from_doc(lambda pts: pts[7].pop("name"))(c, "noname.pp"), ""),
        "pp_nan": (lambda c: pp_from_doc(lambda pts: pts[7].update(x="nan"))(c, "nan.pp"), ""),
        "pp_unknown_name": (lambda c: pp_from_doc(lambda pts: pts[7].update(name="wither_top"))(c, "unknown.pp"), ""),
        "directory": (lambda c: c.folder("folder.landmarks.json"), ""),
    }


# Landmark faults also given to register (the rest run on measure only).
REGISTER_LANDMARK_FAULTS = ("missing", "not_json", "unknown_name", "nan_coordinates", "three_placed", "mm_values_labelled_m")


def build_cases() -> list[Case]:
    cases: list[Case] = []

    def add(name: str, build: Callable[[Ctx], Run], note: str = "") -> None:
        cases.append(Case(name, build, note))

    def add_out_faults(command: str, argv: Callable[[Ctx], list[str]], out_name: str, timeout: float = DEFAULT_TIMEOUT_S,
                       empty_only: bool = False) -> None:  # fmt: skip
        """``command``'s output folder (``OUT`` in ``argv(c)``, else appended) an existing file, (for a
        command that writes only into an empty folder) a full folder, under a file, and in a read-only
        folder (as ``out_name``)."""
        add(f"{command}:out_is_file", lambda c: _out(argv(c), c.write("existing_file", "x\n"), timeout))
        if empty_only:
            add(f"{command}:out_nonempty_folder", lambda c: _out(argv(c), _nonempty(c, "full_folder"), timeout))
        add(f"{command}:out_parent_is_file", lambda c: _out(argv(c), c.file_as_parent("parent_file"), timeout))
        add(f"{command}:out_in_readonly_folder", lambda c: _out(argv(c), c.readonly_folder("ro_out") / out_name, timeout))

    def add_model_faults(command: str, argv: Callable[[Ctx], list[str]], timeout: float = DEFAULT_TIMEOUT_S) -> None:
        """``command`` given each of the broken models of :data:`CROSS_MODEL_FAULTS` after ``argv(c)``."""
        for fault in CROSS_MODEL_FAULTS:
            add(f"{command}:model_{fault}", lambda c, fault=fault: _named([*argv(c), "--model"], mfaults[fault](c), timeout=timeout))

    mfaults = model_faults()
    lfaults = landmark_faults(GT_LANDMARKS)  # for measure, on the true mesh
    scan_lfaults = landmark_faults(SAMPLE_LANDMARKS)  # for register, on the fused scan

    # ---- info --model --------------------------------------------------------------------------
    add("info:control_shipped_model", lambda c: Run(["info"], None, control=True))
    for fault, make in mfaults.items():
        add(f"info:model_{fault}", lambda c, make=make: _named(["info", "--model"], make(c)))

    # ---- measure: meshes ---------------------------------------------------------------------------
    add("measure:control_rest_mesh_m", lambda c: Run(["measure", str(c.rest_mesh("rest_m.ply"))], None, control=True))
    add("measure:rest_mesh_mm_detected", lambda c: _named(["measure"], c.rest_mesh("rest_mm.ply", 1000.0), accept=True),
        "millimetres with units detected: a readable input, exit 0 is right")
    add("measure:rest_mesh_mm_declared_m", lambda c: _named(["measure"], c.rest_mesh("rest_mm_as_m.ply", 1000.0), ["--units", "m"]),
        "a 1.5 km goat if believed")  # fmt: skip
    add("measure:rest_mesh_m_declared_mm", lambda c: _named(["measure"], c.rest_mesh("rest_m_as_mm.ply"), ["--units", "mm"]),
        "a 1.5 mm goat if believed")  # fmt: skip
    add("measure:rest_mesh_x1e-3", lambda c: _named(["measure"], c.rest_mesh("rest_tiny.ply", 1e-3)), "a 1.5 mm goat")
    add("measure:rest_mesh_x1e6", lambda c: _named(["measure"], c.rest_mesh("rest_huge.ply", 1e6)), "a 1.5 km goat")
    add("measure:rest_mesh_collapsed", lambda c: _named(["measure"], c.rest_mesh("rest_point.ply", 0.0)), "every vertex at the origin")
    add("measure:mesh_missing", lambda c: _named(["measure"], c.dir / "no_such_mesh.ply"))
    add("measure:mesh_empty_file", lambda c: _named(["measure"], c.write("empty_mesh.ply", b"")))
    add("measure:mesh_text_ply", lambda c: _named(["measure"], c.write("text_mesh.ply", "hello, I am not a mesh\n")))
    add("measure:mesh_text_obj", lambda c: _named(["measure"], c.write("text_mesh.obj", "hello, I am not a mesh\n")),
        "an OBJ of text lines parses as an empty mesh")
    add("measure:mesh_suffix_txt", lambda c: _named(["measure"], c.write("mesh_as.txt", ply_text(*box_mesh()))))
    add("measure:mesh_npz_named_ply", lambda c: _named(["measure"], c.copy(SHIPPED_MODEL, "model_named.ply")))
    add("measure:ply_zero_faces", lambda c: _named(["measure"], c.mesh("nofaces.ply", c.assets.model["v_template"], np.zeros((0, 3), int))))
    add("measure:ply_zero_vertices", lambda c: _named(["measure"], c.mesh("novertices.ply", np.zeros((0, 3)), np.zeros((0, 3), int))))
    add("measure:ply_truncated_binary", lambda c: _named(["measure"], _truncated_fit_mesh(c)))
    add("measure:ply_nan_vertices", lambda c: _named(["measure"], c.rest_mesh("nan_vertices.ply", change=lambda v: v.__setitem__((slice(10, 20), 0), np.nan))))
    add("measure:ply_face_index_out_of_range", lambda c: _named(["measure"], _mesh_bad_face(c)))
    add("measure:foreign_box_no_landmarks", lambda c: _named(["measure"], c.mesh("box.ply", *box_mesh())))
    add("measure:foreign_scan_no_landmarks", lambda c: _named(["measure"], c.copy(SAMPLE_SCAN, "fused_scan.ply")))
    add("measure:units_cm", lambda c: Run(["measure", str(c.rest_mesh("rest_cm.ply")), "--units", "cm"], None),
        "argparse refuses the choice")
    add("measure:foreign_box_with_scan_landmarks", lambda c: _box_with_landmarks(c),
        "landmarks of another object: may measure nonsense (either file may be named)")

    # ---- measure --landmarks (on the sample frame's true mesh, with its true landmarks as the base) --------
    add("measure:control_mesh_with_landmarks", lambda c: Run(["measure", str(GT_MESH), "--landmarks", str(GT_LANDMARKS)], None, control=True))
    for fault, (make, note) in lfaults.items():
        add(f"measure:landmarks_{fault}", lambda c, make=make: _named(["measure", str(GT_MESH), "--landmarks"], make(c)), note)

    # ---- measure: fit folders ------------------------------------------------------------------------
    add("measure:control_fit_folder", lambda c: Run(["measure", str(c.fit("fit_ok"))], None, control=True))
    add("measure:fit_empty_folder", lambda c: _named(["measure"], c.folder("fit_empty")))
    add("measure:fit_without_rest_ply", lambda c: _named(["measure"], _fit_without(c, "fit_norest", "rest.ply")))
    add("measure:fit_json_not_json", lambda c: _named(["measure"], _fit_json_text(c, "fit_badjson", "{betas: [1, 2")),
        "measure reads rest.ply only")
    add("measure:fit_json_without_pose", lambda c: _named(["measure"], c.fit("fit_nopose", change=lambda d: d.pop("pose"))),
        "the fit's joints (pose) removed; measure reads rest.ply only")  # fmt: skip
    add("measure:fit_unfinished_no_fit_json", lambda c: _named(["measure"], _fit_without(c, "fit_unfinished", "fit.json")),
        "meshes but no fit.json: an unfinished fit")
    add("measure:fit_rest_ply_empty", lambda c: _named(["measure"], _fit_rest(c, "fit_restempty", b"")))
    add("measure:fit_rest_ply_nan", lambda c: _named(["measure"], _fit_rest(c, "fit_restnan", _rest_with_nan(c))))
    add("measure:fit_rest_ply_foreign", lambda c: _named(["measure"], _fit_rest(c, "fit_restbox", ply_text(*box_mesh()).encode())))
    add("measure:fit_rest_ply_is_folder", lambda c: _named(["measure"], _fit_rest_folder(c, "fit_restdir")))

    # ---- measure --out ----------------------------------------------------------------------------------
    add("measure:out_is_directory", lambda c: _out(["measure", str(c.rest_mesh("rest.ply")), "--out"], c.folder("out_dir.json")))
    add("measure:out_parent_is_file", lambda c: _out(["measure", str(c.rest_mesh("rest.ply")), "--out"], c.file_as_parent("parent_file")))
    add("measure:out_in_readonly_folder", lambda c: _out(["measure", str(c.rest_mesh("rest.ply")), "--out"], c.readonly_folder("ro_out") / "measure_out.json"))
    add("measure:out_is_the_mesh", lambda c: _out_is_input(c, "rest_in.ply"))
    add("measure:out_is_the_landmarks", lambda c: _out_is_landmarks(c))

    add_model_faults("measure", lambda c: ["measure", str(c.rest_mesh("rest.ply"))])

    # ---- register: scans, landmarks, datasets, outputs ----------------------------------------------------
    lm = ["--landmarks", str(SAMPLE_LANDMARKS)]
    add("register:scan_missing", lambda c: _reg(c, c.dir / "no_such_scan.ply", lm))
    add("register:scan_empty_file", lambda c: _reg(c, c.write("empty_scan.ply", b""), lm))
    add("register:scan_text_ply", lambda c: _reg(c, c.write("text_scan.ply", "not a scan\n"), lm))
    add("register:scan_suffix_txt", lambda c: _reg(c, c.write("scan_as.txt", SAMPLE_SCAN.read_bytes()), lm))
    add("register:scan_zero_vertices", lambda c: _reg(c, c.mesh("novert_scan.ply", np.zeros((0, 3)), np.zeros((0, 3), int)), lm))
    add("register:scan_nan_vertices", lambda c: _reg(c, c.rest_mesh("nan_scan.ply", change=lambda v: v.__setitem__((slice(0, 50), 1), np.nan)), lm))
    add("register:scan_is_npz", lambda c: _reg(c, c.copy(SHIPPED_MODEL, "model_scan.ply"), lm))
    add("register:no_landmarks_beside_scan", lambda c: _reg_no_lms(c))
    for fault in REGISTER_LANDMARK_FAULTS:
        make, note = scan_lfaults[fault]
        add(f"register:landmarks_{fault}", lambda c, make=make: _named(["register", str(SAMPLE_SCAN), "--out", str(c.out("fit")), "--landmarks"],
                                                                       make(c), timeout=FIT_TIMEOUT_S), note)  # fmt: skip
    add("register:dataset_empty_folder", lambda c: _named(["register"], c.folder("dataset_empty"), ["--out", str(c.out("fits"))]))
    add("register:dataset_scan_without_landmarks", lambda c: _named(["register"], _dataset(c, "dataset_nolms", landmarks=False), ["--out", str(c.out("fits"))], timeout=FIT_TIMEOUT_S),
        "the scan is skipped with a line, then the refusal")  # fmt: skip
    add("register:dataset_broken_scan", lambda c: Run(["register", str(_dataset(c, "dataset_broken", broken=True)), "--out", str(c.out("fits")), "--workers", "1"],
                                                       ("s1.ply", "dataset_broken"), FIT_TIMEOUT_S),
        "the broken scan s1.ply (with landmarks) in a plain dataset folder; the refusal may name the scan or the dataset")  # fmt: skip
    add("register:dataset_index_not_json", lambda c: _named(["register"], _synth_dataset(c, "dataset_badindex", "{not json"), ["--out", str(c.out("fits"))]))
    add("register:dataset_index_lists_missing_scan", lambda c: _named(["register"], _synth_dataset(c, "dataset_missingscan", None), ["--out", str(c.out("fits"))]))
    add("register:workers_0", lambda c: Run(["register", str(_dataset(c, "dataset_w0")), "--out", str(c.out("fits")), "--workers", "0"], None, timeout=FIT_TIMEOUT_S))
    add("register:workers_negative", lambda c: Run(["register", str(_dataset(c, "dataset_wneg")), "--out", str(c.out("fits")), "--workers", "-2"], None, timeout=FIT_TIMEOUT_S))
    add_out_faults("register", lambda c: ["register", str(SAMPLE_SCAN), "--out"], "fit_out_dir", FIT_TIMEOUT_S)
    add("register:out_is_the_scan", lambda c: _reg_out_is_scan(c))
    add_model_faults("register", lambda c: ["register", str(SAMPLE_SCAN), "--out", str(c.out("fit"))], FIT_TIMEOUT_S)

    # ---- shape-space ------------------------------------------------------------------------------------
    def ss(c: Ctx, bad: Path, extra=(), **kw) -> Run:
        return _named(["shape-space"], bad, [*map(str, c.good_fits()), "--out", str(c.out("space.npz")), *extra], **kw)

    add("shape-space:control_three_fits", lambda c: Run(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()),
                                                          "--out", str(c.out("space.npz")), "--components", "2"], None, control=True))  # fmt: skip
    add("shape-space:fit_dir_missing", lambda c: ss(c, c.dir / "no_such_fit"))
    add("shape-space:fit_dir_is_file", lambda c: ss(c, c.write("fit_file", "x\n")))
    add("shape-space:folder_without_fits", lambda c: ss(c, c.folder("no_fits_here")))
    add("shape-space:one_fit_only", lambda c: Run(["shape-space", str(c.fit("fit_alone")), "--out", str(c.out("space.npz"))], None),
        "one goat: no component can be learned")  # fmt: skip
    add("shape-space:two_fits_one_goat", lambda c: Run(["shape-space", str(c.fit("fit_same1", "goat_x")), str(c.fit("fit_same2", "goat_x", rest_scale=(1.02, 1, 1))),
                                                         "--out", str(c.out("space.npz"))], None), "two fits of one goat: no component")  # fmt: skip
    add("shape-space:fit_json_not_json", lambda c: ss(c, _fit_json_text(c, "fit_badjson", "{betas: [1, 2")))
    for key in ("format", "betas", "pose", "transl", "scale", "source"):
        add(f"shape-space:fit_json_without_{key}", lambda c, key=key: ss(c, c.fit(f"fit_no{key}", change=lambda d: d.pop(key))),
            "fit.json has no 'joints' key: 'pose' holds the joints" if key == "pose" else "")  # fmt: skip
    add("shape-space:fit_json_scale_negative", lambda c: ss(c, c.fit("fit_negscale", change=lambda d: d.update(scale=-1.0))))
    add("shape-space:fit_json_betas_nan", lambda c: ss(c, c.fit("fit_nanbetas", change=lambda d: d["betas"].__setitem__(0, float("nan")))))
    add("shape-space:fit_json_pose_40_joints", lambda c: ss(c, c.fit("fit_pose40", change=lambda d: d["pose"].pop())), "41 joints expected")
    add("shape-space:fit_without_rest_ply", lambda c: ss(c, _fit_without(c, "fit_norest", "rest.ply")))
    add("shape-space:fit_without_posed_ply", lambda c: ss(c, _fit_without(c, "fit_noposed", "posed.ply")))
    add("shape-space:fit_unfinished_no_fit_json", lambda c: ss(c, _fit_without(c, "fit_unfinished", "fit.json")))
    add("shape-space:fit_rest_ply_nan", lambda c: ss(c, _fit_rest(c, "fit_restnan", _rest_with_nan(c))))
    add("shape-space:fit_rest_ply_foreign", lambda c: ss(c, _fit_rest(c, "fit_restbox", ply_text(*box_mesh()).encode())))
    add("shape-space:fit_rest_ply_mm", lambda c: ss(c, _fit_rest(c, "fit_restmm", ply_text(c.assets.model["v_template"] * 1000.0, c.assets.model["f"]).encode())),
        "rest.ply is metres by definition: a mm one is a 1000x goat")  # fmt: skip
    add("shape-space:components_0", lambda c: Run(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out", str(c.out("space.npz")), "--components", "0"], None))
    add("shape-space:components_negative", lambda c: Run(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out", str(c.out("space.npz")), "--components", "-3"], None))
    add("shape-space:out_not_npz", lambda c: _out(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out"], c.out("space.txt")))
    add("shape-space:out_is_directory", lambda c: _out(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out"], c.folder("space_dir.npz")))
    add("shape-space:out_parent_is_file", lambda c: _out(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out"], c.file_as_parent("parent_file").with_suffix(".npz")))
    add("shape-space:out_in_readonly_folder", lambda c: _out(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out"], c.readonly_folder("ro_out") / "space_out.npz"))
    add("shape-space:out_is_the_base_model", lambda c: _ss_out_is_model(c))
    add_model_faults("shape-space", lambda c: ["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--out", str(c.out("space.npz"))])

    # ---- fit-rgbd: frame folders, keypoints, recordings, arguments, outputs ----------------------------
    def rg(c: Ctx, source: Path, named: Path | str | None = "source", extra=(), **kw) -> Run:
        named = source if named == "source" else named
        kw.setdefault("timeout", FIT_TIMEOUT_S)
        return Run(["fit-rgbd", str(source), "--out", str(c.out("fit")), *extra], named, **kw)

    add("fit-rgbd:source_missing", lambda c: rg(c, c.dir / "no_such_frame"))
    add("fit-rgbd:source_text_file", lambda c: rg(c, c.write("frame.txt", "not a frame\n")))
    add("fit-rgbd:source_empty_folder", lambda c: rg(c, c.folder("empty_frames")))
    add("fit-rgbd:frame_without_depth", lambda c: _frame_rm(c, rg, "frame_nodepth", "depth.png"))
    add("fit-rgbd:frame_without_color", lambda c: _frame_rm(c, rg, "frame_nocolor", "color.png"))
    add("fit-rgbd:frame_without_intrinsics", lambda c: _frame_rm(c, rg, "frame_nointr", "intrinsics.json", named_folder=True),
        "no intrinsics.json: the folder is not a frame folder")
    add("fit-rgbd:depth_corrupt", lambda c: _frame_file(c, rg, "frame_depthbad", "depth.png", _corrupt_png(SAMPLE_VIEW / "depth.png")))
    add("fit-rgbd:depth_8bit", lambda c: _frame_file(c, rg, "frame_depth8", "depth.png", (SAMPLE_VIEW / "mask.png").read_bytes()))
    add("fit-rgbd:depth_wrong_size", lambda c: _frame_file(c, rg, "frame_depthsize", "depth.png", png_bytes(np.full((288, 320), 1500, np.uint16)), named_folder=True),
        "depth and colour disagree in size: the frame folder is named")
    add("fit-rgbd:depth_all_zero", lambda c: _frame_file(c, rg, "frame_depthzero", "depth.png", png_bytes(np.zeros((576, 640), np.uint16)), named_folder=True),
        "no reading at all")  # fmt: skip
    add("fit-rgbd:depth_constant_wall", lambda c: _frame_file(c, rg, "frame_depthwall", "depth.png", png_bytes(np.full((576, 640), 2000, np.uint16)), named_folder=True),
        "a flat wall 2 m away, no goat")  # fmt: skip
    add("fit-rgbd:color_corrupt", lambda c: _frame_file(c, rg, "frame_colorbad", "color.png", _corrupt_png(SAMPLE_VIEW / "color.png")))
    add("fit-rgbd:mask_corrupt", lambda c: _frame_file(c, rg, "frame_maskbad", "mask.png", b"\x89PNG\r\n\x1a\n garbage"))
    add("fit-rgbd:mask_wrong_size", lambda c: _frame_file(c, rg, "frame_masksize", "mask.png", png_bytes(np.full((100, 100), 255, np.uint8)), named_folder=True),
        "mask and depth disagree in size: the frame folder is named")
    add("fit-rgbd:mask_empty_goat", lambda c: _frame_file(c, rg, "frame_maskzero", "mask.png", png_bytes(np.zeros((576, 640), np.uint8)), named_folder=True),
        "a mask with no goat pixel")  # fmt: skip
    add("fit-rgbd:intrinsics_not_json", lambda c: _frame_file(c, rg, "frame_intrjson", "intrinsics.json", b"{fx: 500"))
    add("fit-rgbd:intrinsics_nan_fx", lambda c: _intr(c, rg, "frame_intrnan", fx=float("nan")))
    add("fit-rgbd:intrinsics_fx_negative", lambda c: _intr(c, rg, "frame_intrneg", fx=-504.61))
    add("fit-rgbd:intrinsics_without_cx", lambda c: _intr(c, rg, "frame_intrnocx", drop="cx"))
    add("fit-rgbd:intrinsics_format_foreign", lambda c: _intr(c, rg, "frame_intrfmt", format="opencv"))
    add("fit-rgbd:intrinsics_width_mismatch", lambda c: _intr(c, rg, "frame_intrwidth", named_folder=True, width=320),
        "intrinsics and depth disagree in size: the frame folder is named")
    add("fit-rgbd:intrinsics_fx_x10", lambda c: _intr(c, rg, "frame_intrx10", named_folder=True, fx=5046.1, fy=5047.3),
        "wrong intrinsics: a goat 10x too large")
    add("fit-rgbd:intrinsics_fx_div10", lambda c: _intr(c, rg, "frame_intrdiv10", named_folder=True, fx=50.461, fy=50.473),
        "wrong intrinsics: a goat 10x too small")
    add("fit-rgbd:keypoints_json_not_json", lambda c: _frame_file(c, rg, "frame_kpjson", "keypoints.json", b"{nose: [1, 2]"))
    add("fit-rgbd:keypoints_json_format_foreign", lambda c: _frame_file(c, rg, "frame_kpfmt", "keypoints.json", _kp_doc(fmt="coco")))
    add("fit-rgbd:keypoints_json_nan_uv", lambda c: _frame_file(c, rg, "frame_kpnan", "keypoints.json", _kp_doc(uv=[float("nan"), 10.0])))
    add("fit-rgbd:keypoints_json_confidence_2", lambda c: _frame_file(c, rg, "frame_kpconf", "keypoints.json", _kp_doc(conf=2.0)))
    add("fit-rgbd:keypoints_option_missing_file", lambda c: rg(c, c.frame("frame_kpopt"), c.dir / "no_such_keypoints.json", ["--keypoints", str(c.dir / "no_such_keypoints.json")]))
    add("fit-rgbd:keypoints_and_detector", lambda c: rg(c, c.frame("frame_both"), None, ["--keypoints", str(c.write("k.json", _kp_doc())), "--detector", "onnx:x.onnx"]))
    add("fit-rgbd:detector_unknown_plugin", lambda c: rg(c, c.frame("frame_det"), None, ["--detector", "nonsense"]), "argument fault: the plugin name")
    add("fit-rgbd:detector_missing_model_file", lambda c: rg(c, c.frame("frame_det2"), "no_such_detector.onnx", ["--detector", f"onnx:{c.dir / 'no_such_detector.onnx'}"]),
        "onnxruntime may be missing instead: then the line names it, not the file")  # fmt: skip
    add("fit-rgbd:sequence_all_frames_broken", lambda c: rg(c, _sequence(c, "seq_allbad", good=0, bad=2), "depth.png"))
    add("fit-rgbd:sequence_one_frame_broken", lambda c: rg(c, _sequence(c, "seq_onebad", good=1, bad=1), "depth.png", accept=True),
        "a good frame and a broken one: fitting the good one (exit 0) is a right answer")
    add("fit-rgbd:max_frames_negative", lambda c: rg(c, SAMPLE_SEQUENCE, None, ["--max-frames", "-1"]))
    add("fit-rgbd:max_frames_zero", lambda c: rg(c, SAMPLE_SEQUENCE, None, ["--max-frames", "0"]), "0 frames asked for: a 12-frame sequence")
    add("fit-rgbd:mkv_text_file", lambda c: rg(c, c.write("text.mkv", "not a recording\n")))
    add("fit-rgbd:mkv_empty_file", lambda c: rg(c, c.write("empty.mkv", b"")))
    add("fit-rgbd:mkv_is_png", lambda c: rg(c, c.copy(SAMPLE_VIEW / "color.png", "picture.mkv")))
    add("fit-rgbd:mkv_intact_mug", lambda c: rg(c, c.copy(c.recording(), "mug.mkv")), "the real recording: a mug on a table, no goat")
    for pct in (10, 50, 77, 95):
        add(f"fit-rgbd:mkv_truncated_{pct}pct", lambda c, pct=pct: rg(c, c.write(f"cut{pct}.mkv", c.recording().read_bytes()[: c.recording().stat().st_size * pct // 100])))
    add_out_faults("fit-rgbd", lambda c: ["fit-rgbd", str(c.frame("frame_ok")), "--out"], "fit_out_dir", FIT_TIMEOUT_S)
    add_model_faults("fit-rgbd", lambda c: ["fit-rgbd", str(c.frame("frame_ok")), "--out", str(c.out("fit"))], FIT_TIMEOUT_S)

    # ---- synth ---------------------------------------------------------------------------------------------
    def small(command: str, out_name: str, workload: list[str]) -> Callable[..., Run]:
        """``command`` writing ``out_name`` on a small ``workload``, then the fault's arguments (after
        the workload: argparse keeps the last value)."""
        return lambda c, *extra: Run([command, str(c.out(out_name)), *workload, *extra], None)

    sy = small("synth", "dataset", SYNTH_SMALL)

    synth_faults = {  # case -> the fault's arguments (and a note)
        "frames_negative": ("--frames", "-1"), "frames_0": ("--frames", "0"), "goats_0": ("--goats", "0"),
        "goats_negative": ("--goats", "-2"), "views_0": ("--views", "0"), "views_9": ("--views", "9"),
        "category_nonsense": ("--categories", "standing", "dancing"),
    }  # fmt: skip
    for name, fault in synth_faults.items():
        add(f"synth:{name}", lambda c, fault=fault: sy(c, *fault))
    add("synth:seed_negative", lambda c: sy(c, "--seed", "-1"), "numpy refuses negative seeds")
    add_out_faults("synth", lambda c: ["synth", "OUT", *SYNTH_SMALL], "dataset_out", empty_only=True)
    add_model_faults("synth", lambda c: ["synth", str(c.out("dataset")), *SYNTH_SMALL])

    # ---- synth-view -------------------------------------------------------------------------------------
    sv = small("synth-view", "seq", SYNTH_VIEW_SMALL)

    view_faults = {
        "frames_negative": ("--frames", "-1"), "frames_0": ("--frames", "0"), "category_nonsense": ("--category", "nonsense"),
        "view_nonsense": ("--view", "nonsense"), "seed_negative": ("--seed", "-1"),
    }  # fmt: skip
    for name, fault in view_faults.items():
        add(f"synth-view:{name}", lambda c, fault=fault: sv(c, *fault))
    add_out_faults("synth-view", lambda c: ["synth-view", "OUT", *SYNTH_VIEW_SMALL], "seq_out", empty_only=True)
    add_model_faults("synth-view", lambda c: ["synth-view", str(c.out("seq")), *SYNTH_VIEW_SMALL])

    # ---- pictures ---------------------------------------------------------------------------------------
    def pics(c: Ctx, frame: Path, named: Path | str | None = "frame", out: Path | None = None) -> Run:
        named = frame if named == "frame" else named
        return Run(["pictures", "--frame", str(frame), "--out", str(out or c.out("pics"))], named)

    add("pictures:frame_missing", lambda c: pics(c, c.dir / "no_such_frame"))
    add("pictures:frame_is_file", lambda c: pics(c, c.write("frame_file", "x\n")))
    add("pictures:frame_is_a_view_folder", lambda c: pics(c, c.copy(SAMPLE_VIEW, "just_a_view")), "a frame folder of fit-rgbd, not a synthetic frame")
    add("pictures:cameras_json_not_json", lambda c: pics(c, _synth_frame(c, "frame_badcams", lambda f: (f / "cameras.json").write_text("{cameras: ")), "cameras.json"))
    add("pictures:cameras_json_empty_list", lambda c: pics(c, _synth_frame(c, "frame_nocams", lambda f: (f / "cameras.json").write_text(
        json.dumps({"format": "goatlab.cameras/1", "cameras": []}))), "cameras.json"), "no camera: nothing to draw")  # fmt: skip
    add("pictures:view_folder_missing", lambda c: pics(c, _synth_frame(c, "frame_noview", lambda f: shutil.rmtree(f / "views" / "back_right")), "back_right"))
    add("pictures:view_depth_corrupt", lambda c: pics(c, _synth_frame(c, "frame_baddepth", lambda f: (f / "views" / "rear" / "depth.png").write_bytes(
        _corrupt_png(SAMPLE_VIEW / "depth.png"))), "depth.png"))  # fmt: skip
    add("pictures:scan_ply_missing", lambda c: pics(c, _synth_frame(c, "frame_noscan", lambda f: (f / "scan.ply").unlink()), "scan.ply"))
    add("pictures:gt_mesh_missing", lambda c: pics(c, _synth_frame(c, "frame_nogt", lambda f: (f / "gt" / "mesh.ply").unlink()), "mesh.ply"))
    add("pictures:out_is_file", lambda c: pics(c, SAMPLE_FRAME, c.dir / "existing_file", c.write("existing_file", "x\n")))
    add("pictures:out_parent_is_file", lambda c: pics(c, SAMPLE_FRAME, c.dir / "parent_file", c.file_as_parent("parent_file")))
    add("pictures:out_in_readonly_folder", lambda c: pics(c, SAMPLE_FRAME, c.dir / "ro_out", c.readonly_folder("ro_out") / "pics"))
    add("pictures:template_out_is_file", lambda c: _out(["pictures", "--out"], c.write("existing_file", "x\n")), "template pictures (no --frame)")
    add_model_faults("pictures", lambda c: ["pictures", "--out", str(c.out("pics"))])

    # ---- template (path faults only; a refusal must come before the 2.5 min build) -------------------
    add("template:out_is_directory", lambda c: _out(["template", "--out"], c.folder("model_dir.npz"), TEMPLATE_TIMEOUT_S))
    add("template:out_parent_is_file", lambda c: _out(["template", "--out"], c.file_as_parent("parent_file").with_suffix(".npz"), TEMPLATE_TIMEOUT_S))
    add("template:out_in_readonly_folder", lambda c: _out(["template", "--out"], c.readonly_folder("ro_out") / "model_out.npz", TEMPLATE_TIMEOUT_S))
    add("template:out_not_npz", lambda c: _out(["template", "--out"], c.out("model.txt"), TEMPLATE_TIMEOUT_S))
    add("template:herd_0", lambda c: Run(["template", "--out", str(c.out("model.npz")), "--herd", "0"], None, TEMPLATE_TIMEOUT_S))
    add("template:herd_negative", lambda c: Run(["template", "--out", str(c.out("model.npz")), "--herd", "-5"], None, TEMPLATE_TIMEOUT_S))
    return cases


# ---- small builders used by the table ------------------------------------------------------------------


def _named(prefix: list[str], path: Path, suffix=(), **kw) -> Run:
    """``prefix + [path] + suffix``, the refusal naming ``path``."""
    return Run([*prefix, str(path), *suffix], path, **kw)


def _out(args: list[str], out: Path, timeout: float = DEFAULT_TIMEOUT_S) -> Run:
    """An output-path fault: ``OUT`` in ``args`` (or the end) is ``out``, which the refusal must name
    (or, when ``out`` lies under a file or a read-only folder, that file or folder)."""
    argv = [str(out) if a == "OUT" else a for a in args]
    if "OUT" not in args:
        argv.append(str(out))
    # The refusal names the output path, or the existing ancestor at fault (a file, a read-only folder).
    ancestor = next(p for p in out.parents if p.exists())
    at_fault = not out.exists() and (ancestor.is_file() or stat.S_IMODE(ancestor.stat().st_mode) == 0o555)
    return Run(argv, (out, ancestor) if at_fault else out, timeout)


def _box_with_landmarks(c: Ctx) -> Run:
    box, lms = c.mesh("box2.ply", *box_mesh()), c.copy(SAMPLE_LANDMARKS, "scan_lms.landmarks.json")
    return Run(["measure", str(box), "--landmarks", str(lms)], (lms, box))


def _truncated_fit_mesh(c: Ctx) -> Path:
    data = (c.assets.base_fit / "rest.ply").read_bytes()
    return c.write("cut_rest.ply", data[: len(data) // 2])


def _mesh_bad_face(c: Ctx) -> Path:
    m = c.assets.model
    f = m["f"].copy()
    f[100, 1] = len(m["v_template"]) + 5
    return c.mesh("badface.ply", m["v_template"], f)


def _rest_with_nan(c: Ctx) -> bytes:
    m = c.assets.model
    v = m["v_template"].astype(np.float64)
    v[7, 0] = np.nan
    return ply_text(v, m["f"]).encode()


def _fit_without(c: Ctx, rel: str, name: str) -> Path:
    p = c.fit(rel)
    (p / name).unlink()
    return p


def _fit_json_text(c: Ctx, rel: str, text: str) -> Path:
    p = c.fit(rel)
    (p / "fit.json").write_text(text)
    return p


def _fit_rest(c: Ctx, rel: str, content: bytes) -> Path:
    p = c.fit(rel)
    (p / "rest.ply").write_bytes(content)
    return p


def _fit_rest_folder(c: Ctx, rel: str) -> Path:
    p = c.fit(rel)
    (p / "rest.ply").unlink()
    (p / "rest.ply").mkdir()
    return p


def _out_is_input(c: Ctx, rel: str) -> Run:
    mesh = c.rest_mesh(rel)
    return Run(["measure", str(mesh), "--out", str(mesh)], mesh)


def _out_is_landmarks(c: Ctx) -> Run:
    lms = c.copy(SAMPLE_LANDMARKS, "mine.landmarks.json")
    return Run(["measure", str(SAMPLE_SCAN), "--landmarks", str(lms), "--out", str(lms)], lms)


def _reg(c: Ctx, scan: Path, extra: list[str]) -> Run:
    return Run(["register", str(scan), *extra, "--out", str(c.out("fit"))], scan, FIT_TIMEOUT_S)


def _reg_no_lms(c: Ctx) -> Run:
    scan = c.copy(SAMPLE_SCAN, "lonely_scan.ply")
    return Run(["register", str(scan), "--out", str(c.out("fit"))], "lonely_scan.landmarks.json", FIT_TIMEOUT_S)


def _reg_out_is_scan(c: Ctx) -> Run:
    scan = c.copy(SAMPLE_SCAN, "my_scan.ply")
    c.copy(SAMPLE_LANDMARKS, "my_scan.landmarks.json")
    return Run(["register", str(scan), "--out", str(scan)], scan, FIT_TIMEOUT_S)


def _dataset(c: Ctx, rel: str, landmarks: bool = True, broken: bool = False) -> Path:
    """A plain dataset folder: one scan (the sample, or a broken one) with or without its landmarks."""
    d = c.folder(rel)
    if broken:
        (d / "s1.ply").write_text("not a scan\n")
    else:
        shutil.copyfile(SAMPLE_SCAN, d / "s1.ply")
    if landmarks:
        shutil.copyfile(SAMPLE_LANDMARKS, d / "s1.landmarks.json")
    return d


def _synth_dataset(c: Ctx, rel: str, index_text: str | None) -> Path:
    """A synthetic-layout dataset: a broken index.json, or (None) a valid one listing a missing scan."""
    d = c.folder(rel)
    if index_text is None:
        index = json.loads((SAMPLE_FRAME.parents[1] / "index.json").read_text())
        index_text = json.dumps(index)  # lists goat_000/standing_00 ..., none of which is here
    (d / "index.json").write_text(index_text)
    return d


def _nonempty(c: Ctx, rel: str) -> Path:
    d = c.folder(rel)
    (d / "precious.txt").write_text("the user's file\n")
    return d


def _corrupt_png(src: Path) -> bytes:
    """A PNG whose signature and header survive but whose image data is scrambled."""
    data = bytearray(src.read_bytes())
    for i in range(100, len(data) - 20, 97):
        data[i] ^= 0x5A
    return bytes(data)


def _frame_rm(c: Ctx, rg, rel: str, name: str, named_folder: bool = False) -> Run:
    f = c.frame(rel)
    (f / name).unlink()
    return rg(c, f, f if named_folder else name)


def _frame_file(c: Ctx, rg, rel: str, name: str, content: bytes, named_folder: bool = False) -> Run:
    f = c.frame(rel)
    (f / name).write_bytes(content)
    return rg(c, f, f if named_folder else name)


def _intr(c: Ctx, rg, rel: str, named_folder: bool = False, drop: str | None = None, **changes) -> Run:
    f = c.frame(rel)
    doc = json.loads((f / "intrinsics.json").read_text())
    doc.update(changes)
    if drop:
        doc.pop(drop)
    (f / "intrinsics.json").write_text(json.dumps(doc))
    return rg(c, f, f if named_folder else "intrinsics.json")


def _kp_doc(fmt: str = "goatlab.keypoints2d/1", uv=None, conf: float = 0.9, drop: str | None = None) -> bytes:
    entries = [{"name": "withers", "uv": uv or [300.0, 200.0], "confidence": conf},
               {"name": "nose", "uv": [500.0, 180.0], "confidence": 0.8}]  # fmt: skip
    if drop:
        entries[0].pop(drop)
    return json.dumps({"format": fmt, "keypoints": entries}).encode()


def _sequence(c: Ctx, rel: str, good: int, bad: int) -> Path:
    d = c.folder(rel)
    for i in range(good):
        c.frame(f"{rel}/frame_{i:03d}")
    for i in range(good, good + bad):
        f = c.frame(f"{rel}/frame_{i:03d}")
        (f / "depth.png").write_bytes(_corrupt_png(SAMPLE_VIEW / "depth.png"))
    return d


def _synth_frame(c: Ctx, rel: str, change: Callable[[Path], None]) -> Path:
    f = c.copy(SAMPLE_FRAME, rel)
    change(f)
    return f


def _ss_out_is_model(c: Ctx) -> Run:
    model = c.copy(SHIPPED_MODEL, "base_model.npz")
    return Run(["shape-space", str(c.fit("fit_a")), *map(str, c.good_fits()), "--model", str(model), "--out", str(model)], model)


# --------------------------------------------------------------------------------------------------
# Running and classifying


def snapshot(root: Path) -> dict[str, tuple[bool, int, int]]:
    """Every path under ``root``: (is a folder, size, mtime in ns)."""
    seen = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath, n)
            try:
                st = p.lstat()
            except OSError:
                continue
            seen[str(p.relative_to(root))] = (stat.S_ISDIR(st.st_mode), st.st_size, st.st_mtime_ns)
    return seen


def left_behind(before: dict, after: dict) -> list[str]:
    """New paths, and files whose size or time changed (a folder's own times are ignored)."""
    out = []
    for rel, (is_dir, size, mtime) in sorted(after.items()):
        old = before.get(rel)
        if old is None:
            out.append(rel + ("/" if is_dir else ""))
        elif not is_dir and (old[1], old[2]) != (size, mtime):
            out.append(rel + " (changed)")
    return out


def run_process(argv: list[str], cwd: Path, timeout: float) -> tuple[int | None, str, str, float, bool]:
    """Run ``argv`` in its own process group; kill the group at ``timeout``. (rc, stdout, stderr, s, timed out)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip
    timed_out = False
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        timed_out = True
        _kill_group(proc.pid)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            out, err = b"", b""
    wall = time.perf_counter() - t0
    _kill_group(proc.pid)  # workers it left (a Dask cluster) go with it
    return proc.returncode, out.decode(errors="replace"), err.decode(errors="replace"), wall, timed_out


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def flags_of(run: Run, rc: int | None, stderr: str, timed_out: bool, left: list[str]) -> list[str]:
    """Every class that applies, in the order of precedence (see the module docstring)."""
    flags = []
    if "Traceback" in stderr:
        flags.append("traceback")
    if not timed_out and rc is not None and rc < 0:
        flags.append("crashed")
    if timed_out:
        flags.append("timeout")
        return flags
    if rc == 0:
        if not (run.accept or run.control):
            flags.append("exit0_on_bad_input")
        return flags
    if run.control:
        flags.append("control_failed")
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if run.named is not None and not any(Path(n).name in stderr for n in _alternatives(run.named)):
        flags.append("no_file_named")
    if len(lines) > 1:
        flags.append("multi_line")
    if left:
        flags.append("left_files")
    return flags


def run_case(index: int, case: Case, assets: Assets, python: str) -> Result:
    folder = assets.root / f"c{index:03d}"
    try:
        ctx = Ctx(assets, folder)
        run = case.build(ctx)
    except AssetError as e:
        return Result(case.name, case.command, "skipped", ["skipped"], [], None, None, 0.0, 0.0, "", "", [], str(e), case.note)
    except Exception as e:  # a bug of this script: shown, not hidden
        return Result(case.name, case.command, "harness_error", ["harness_error"], [], None, None, 0.0, 0.0, "", "", [],
                      f"{type(e).__name__}: {e}", case.note)  # fmt: skip
    if ctx.skip:
        return Result(case.name, case.command, "skipped", ["skipped"], run.args, _s(run.named), None, 0.0, run.timeout,
                      "", "", [], ctx.skip, case.note)  # fmt: skip
    before = snapshot(folder)
    argv = [python, "-m", "goatlab.cli", *run.args]
    rc, out, err, wall, timed_out = run_process(argv, folder, run.timeout)
    left = left_behind(before, snapshot(folder))
    flags = flags_of(run, rc, err, timed_out, left)
    cls = next((c for c in CLASSES if c in flags), "clean")
    return Result(case.name, case.command, cls, flags or ["clean"], run.args, _s(run.named), rc, wall, run.timeout,
                  out, err, left, "", case.note)  # fmt: skip


def _alternatives(named: Path | str | tuple) -> tuple:
    return named if isinstance(named, tuple) else (named,)


def _s(p: Path | str | tuple | None) -> str | None:
    return None if p is None else " | ".join(str(n) for n in _alternatives(p))


def _make_writable(root: Path) -> None:
    for dirpath, dirnames, _ in os.walk(root):
        for n in dirnames:
            p = Path(dirpath, n)
            try:
                if not p.is_symlink():
                    p.chmod(p.stat().st_mode | stat.S_IWUSR | stat.S_IXUSR | stat.S_IRUSR)
            except OSError:
                pass


def short(text: str, n: int = 140, root: Path | None = None) -> str:
    """One line of at most ``n`` characters; the temporary folder's path shown as ``<tmp>``."""
    if root is not None:
        text = text.replace(str(root), "<tmp>")
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", help="run only the cases whose name contains this substring")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder (its path is printed)")
    ap.add_argument("--json", help="write every result (argv, stdout, stderr, class, flags ...) to this file")
    ap.add_argument("--list", action="store_true", help="list the case names and exit")
    ap.add_argument("--python", default=str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv" / "bin" / "python").exists() else sys.executable,
                    help="the interpreter that runs `-m goatlab.cli` (default: the project's .venv)")  # fmt: skip
    args = ap.parse_args(argv)

    cases = build_cases()
    if args.only:
        cases = [c for c in cases if args.only in c.name]
    if args.list:
        for c in cases:
            print(c.name)
        print(f"{len(cases)} cases")
        return 0
    root = Path(tempfile.mkdtemp(prefix="goatlab_bad_input_"))
    assets = Assets(root, args.python)
    print(f"{len(cases)} cases; inputs under {root}; goatlab run as {args.python} -m goatlab.cli", flush=True)
    results: list[Result] = []
    t0 = time.perf_counter()
    try:
        for i, case in enumerate(cases):
            r = run_case(i, case, assets, args.python)
            results.append(r)
            print(f"[{i + 1:3d}/{len(cases)}] {r.name:<52} {r.cls:<19} {r.wall_s:5.1f}s  {short(r.headline, 100, root)}", flush=True)
    except KeyboardInterrupt:
        print("interrupted: reporting the cases run so far", flush=True)
    finally:
        total = time.perf_counter() - t0
        if args.keep:
            print(f"kept {root}")
        else:
            _make_writable(root)
            shutil.rmtree(root, ignore_errors=True)

    print()
    print(f"{'case':<52} {'class':<19} {'rc':>4} {'s':>5}  first line of stderr")
    print("-" * 230)
    for r in results:
        print(f"{r.name:<52} {r.cls:<19} {'-' if r.rc is None else r.rc:>4} {r.wall_s:5.1f}  {short(r.headline, 140, root)}")
    print()
    counts = Counter(r.cls for r in results)
    print(f"summary ({len(results)} cases, {total / 60:.1f} min):")
    for cls in CLASSES:
        if counts[cls]:
            print(f"  {cls:<19} {counts[cls]}")
    by_command: dict[str, Counter] = {}
    for r in results:
        by_command.setdefault(r.command, Counter())[r.cls] += 1
    print("by command:")
    for command, cnt in by_command.items():
        print(f"  {command:<12} " + ", ".join(f"{k} {v}" for k, v in sorted(cnt.items(), key=lambda kv: CLASSES.index(kv[0]))))
    if args.json:
        rows = [dict(dataclasses.asdict(r), headline=r.headline) for r in results]
        Path(args.json).write_text(json.dumps({"cases": rows, "summary": dict(counts), "minutes": total / 60}, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
