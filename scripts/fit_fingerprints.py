"""Run the default-stage fits on the shipped benchmark frames and compare their outputs bit for bit.

A restructuring of the code must not change a fit. This runs, through the ``goatlab`` command:

- ``register`` (default stages) of two shipped fused scans with their landmarks;
- ``fit-rgbd`` of one shipped single frame (cold fit) and of the shipped 12-frame walk (cold fit,
  Gauss-Newton tracking, recoveries, one shape fitted to the keyframes);

then either keeps every output file as the reference (``--save REF``) or compares the new outputs with
it (``--compare REF``): mesh and array files byte for byte, JSON files value for value with only the
run's timings and paths left out. Exit 1 where anything differs, with the first differing values.

    python scripts/fit_fingerprints.py --save /tmp/before      # on the old code
    python scripts/fit_fingerprints.py --compare /tmp/before   # on the new code
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANS = ("goat_000/standing_00", "goat_001/walking_00")
VOLATILE = ("timings", "seconds", "time", "elapsed", "wall", "created", "date", "path", "source", "command", "version")


def run_all(out: Path) -> None:
    """Every default-stage fit of the check into ``out`` (one folder each)."""
    goatlab = [sys.executable, "-m", "goatlab.cli"]
    jobs = {f"register_{s.replace('/', '_')}": ["register", str(ROOT / "sample_data/synth" / s / "scan.ply"),
                                                 "--landmarks", str(ROOT / "sample_data/synth" / s / "scan.landmarks.json")]
            for s in SCANS}  # fmt: skip
    jobs["rgbd_frame_000"] = ["fit-rgbd", str(ROOT / "sample_data/sequence/frame_000")]
    jobs["rgbd_sequence"] = ["fit-rgbd", str(ROOT / "sample_data/sequence")]
    for name, args in jobs.items():
        print(f"{name}: goatlab {' '.join(args[:1])} ...", flush=True)
        subprocess.run([*goatlab, *args, "--out", str(out / name)], check=True, stdout=subprocess.DEVNULL)


def volatile(key: str) -> bool:
    return any(word in key.lower() for word in VOLATILE)


def json_diff(a, b, where: str) -> list[str]:
    """Where two JSON documents differ (exact equality of numbers), timings and paths left out."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}: keys {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
        for k in sorted(set(a) & set(b)):
            if not volatile(k):
                out += json_diff(a[k], b[k], f"{where}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in json_diff(x, y, f"{where}[{i}]")]
    return [] if a == b or (a != a and b != b) else [f"{where}: {a!r} != {b!r}"]


def compare(ref: Path, new: Path) -> list[str]:
    """Every difference between two output trees."""
    diffs = []
    names = {p.relative_to(ref) for p in ref.rglob("*") if p.is_file()}
    new_names = {p.relative_to(new) for p in new.rglob("*") if p.is_file()}
    diffs += [f"only in one run: {n}" for n in sorted(names ^ new_names)]
    for name in sorted(names & new_names):
        a, b = ref / name, new / name
        if name.suffix == ".json":
            diffs += json_diff(json.loads(a.read_text()), json.loads(b.read_text()), str(name))
        elif name.suffix != ".log" and a.read_bytes() != b.read_bytes():
            diffs.append(f"{name}: bytes differ")
    return diffs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, help="keep the outputs here as the reference")
    group.add_argument("--compare", type=Path, help="compare the outputs with this reference")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run_all(Path(tmp))
        if args.save:
            shutil.rmtree(args.save, ignore_errors=True)
            shutil.copytree(tmp, args.save)
            print(f"reference kept in {args.save}")
            return
        diffs = compare(args.compare, Path(tmp))
    files = sum(1 for p in args.compare.rglob("*") if p.is_file())
    if diffs:
        print(f"{len(diffs)} differences over {files} files:\n  " + "\n  ".join(diffs[:30]))
        sys.exit(1)
    print(f"bit-identical: {files} output files of {len(SCANS)} registrations and 2 single-view fits")


if __name__ == "__main__":
    main()
