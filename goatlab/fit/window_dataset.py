"""``goatlab fuse --window N``: a fused dataset's captures fused N at a time through the goat model.

The dataset is what :func:`goatlab.capture.fuse_recordings.fuse_recordings` writes
(``OUT/<pass>/<capture>/views/<camera>/`` with the goat's masks, ``cameras.json``, ``index.json``).
Each pass (one goat's walk past the rig) is cut into consecutive windows of N captures with a goat
(a last run of fewer than N is left out; with ``--stride S`` a window spans (N - 1) S + 1
captures, all fitted, every S-th fused); each window goes through
:func:`goatlab.fit.window_fusion.fuse_window` and is written, as a frame of the dataset layout, to
``OUT/<pass>/window_<first>-<last>/``:

- ``scan.ply``: the window's scan posed as its reference (middle) capture, the rig's world, metres;
- ``canonical.ply``: the same surface in the canonical pose (the fit's rest shape, model frame);
- ``cameras.json``: the reference capture's cameras;
- ``window.json`` (``goatlab.window/1``): the captures, the reference, each capture's fit quality
  (flag, chamfer mm, cold or tracked, refined, fused, its alignment to the reference), seconds.

``index.json`` gains ``windows``: per window its path, captures, reference and fit quality. A
window's folder is written under a hidden name and renamed when complete, so a second run skips it.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

from goatlab.capture.cameras import read_cameras, write_cameras
from goatlab.capture.frames import read_frame
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.rig_observation import RigFrame
from goatlab.fit.window_fusion import WindowConfig, fuse_window
from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json
from goatlab.io.meshes import save_mesh

WINDOW_FORMAT = "goatlab.window/1"
_TMP = ".partial-"


def dataset_windows(root: Path, window: int, stride: int = 1) -> dict[str, list[list[str]]]:
    """Pass -> its windows from ``index.json``, each the consecutive capture paths (``pass/capture``)
    that ``window`` captures every ``stride``-th span: ``(window - 1) * stride + 1`` (all are fitted,
    every ``stride``-th fused).

    Raises:
        GoatlabInputError: no index, ``window`` or ``stride`` under 1, or a window longer than every pass.
    """
    if stride < 1:
        raise GoatlabInputError(f"--stride must be at least 1 (every capture fused), got {stride}")
    index = read_json(root / "index.json")
    passes: dict[str, list[tuple[int, str]]] = {}
    for f in index.get("frames", []):
        passes.setdefault(f["goat"], []).append((int(f["index"]), f["path"]))
    longest = max((len(v) for v in passes.values()), default=0)
    span = (window - 1) * stride + 1
    if window < 1 or span > longest:
        where = f"the longest pass holds {longest}" if longest else "the dataset holds none"
        spans = f" (stride {stride}: {span} captures)" if stride > 1 and window >= 1 else ""
        raise GoatlabInputError(f"--window {window}{spans}: a window is 1 to as many captures with a goat as a pass "
                                f"holds, and {where} ({root / 'index.json'})")  # fmt: skip
    out = {}
    for name, caps in sorted(passes.items()):
        paths = [p for _, p in sorted(caps)]
        out[name] = [paths[i : i + span] for i in range(0, len(paths) - span + 1, span)]
    return out


def read_rig_frame(folder: Path, name: str) -> RigFrame:
    """A capture folder (``views/<camera>/``, ``cameras.json``) as one :class:`RigFrame`."""
    cameras = {c.name: c for c in read_cameras(folder / "cameras.json")}
    frames = {n: read_frame(folder / "views" / n) for n in cameras if (folder / "views" / n).is_dir()}
    return RigFrame(frames, cameras, name=name)


def fuse_dataset_windows(
    root: str | Path, window: int, fitter: FrameFitter, cfg: WindowConfig = WindowConfig(),
    say: Callable[[str], None] | None = None,
) -> list[dict]:  # fmt: skip
    """Fuse a dataset's passes ``window`` captures at a time, every ``cfg.stride``-th (see the module docstring).

    Returns:
        Each window's index entry (``path``, ``captures``, ``reference``, ``fits``, ``seconds``), also
        written to ``index.json`` under ``windows``.

    Raises:
        GoatlabInputError: as :func:`dataset_windows`.
    """
    root = Path(root)
    entries = []
    for pass_name, windows in dataset_windows(root, window, cfg.stride).items():
        for caps in windows:
            first, last = (c.split("/")[1].removeprefix("capture_") for c in (caps[0], caps[-1]))
            target = root / pass_name / f"window_{first}-{last}"
            done = target / "window.json"
            if done.is_file():
                entries.append(json.loads(done.read_text()))
                continue
            fused = fuse_window([read_rig_frame(root / c, c) for c in caps], fitter, cfg)
            entry = {"format": WINDOW_FORMAT, "path": f"{pass_name}/{target.name}", "captures": caps,
                     "reference": caps[fused.reference], "fits": [c.quality() for c in fused.captures],
                     "seconds": {k: round(v, 3) for k, v in fused.seconds.items()}}  # fmt: skip
            tmp = target.with_name(f"{_TMP}{target.name}")
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir(parents=True)
            save_mesh(tmp / "scan.ply", fused.posed.vertices, fused.posed.faces, keep_previous=False)
            save_mesh(tmp / "canonical.ply", fused.canonical.vertices, fused.canonical.faces, keep_previous=False)
            write_cameras(tmp / "cameras.json", read_cameras(root / entry["reference"] / "cameras.json"),
                          keep_previous=False)  # fmt: skip
            atomic_write_text(tmp / "window.json", json.dumps(entry, indent=1) + "\n", keep_previous=False)
            tmp.rename(target)
            entries.append(entry)
            if say:
                flags = ", ".join(f"{f['flag']} {f['chamfer_mm']:.1f} mm" for f in entry["fits"])
                say(f"  {entry['path']}: {sum(f['fused'] for f in entry['fits'])} of {len(caps)} captures fused ({flags})")
    index = read_json(root / "index.json")
    index["windows"] = [{k: e[k] for k in ("path", "captures", "reference", "fits", "seconds")} for e in entries]
    atomic_write_text(root / "index.json", json.dumps(index, indent=1) + "\n")
    return entries
