"""Resumable parallel batches of fits on Dask distributed, and the scans a batch is made of.

A job writes one fit folder. :func:`run_batch` skips jobs whose folder already holds a finished fit
(:func:`goatlab.fit.fit_dir.is_complete`), runs the others on a Dask cluster (a local one by
default, or the scheduler at a given address), and returns one :class:`JobResult` per job: done,
skipped or failed with its error. A job writes into a hidden temporary folder beside its output
folder and renames it into place when the fit is complete, so a crash at any moment loses no
finished fit and leaves nothing that looks like one; the next run clears the leftovers and redoes
the job.

:func:`discover_scans` lists the scans of a synthetic dataset (``index.json``, ``OUT/<goat>/<frame>/
scan.ply`` and ``scan.landmarks.json``) or of a folder of scans with ``<stem>.landmarks.json``
beside each.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import shutil
import sys
import time
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import dask
from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from goatlab.fit.fit_dir import is_complete
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json_format
from goatlab.io.meshes import POINT_SUFFIXES

SYNTH_INDEX_FORMAT = "goatlab.synth-index/1"  # index.json of goatlab.synth.dataset
_TMP, _OLD = ".tmp-", ".old-"

JobFunction = Callable[..., Any]
"""``fn(out_dir: Path, **job.args)``: writes a complete fit folder into ``out_dir`` (see
:func:`goatlab.fit.fit_dir.write_fit_dir`) and returns a small picklable value (its FitResult, say).
It must be importable by the workers: a module-level function of an installed module."""


@dataclasses.dataclass(frozen=True)
class Job:
    """One fit to make: its id (unique in the batch), its output folder and ``fn``'s keyword arguments."""

    id: str
    out_dir: Path
    args: Mapping[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class JobResult:
    """What became of a job. ``error`` is one line, ``traceback`` the whole story (failed jobs only)."""

    id: str
    out_dir: Path
    status: Literal["done", "skipped", "failed"]
    seconds: float = 0.0  # wall time of the job on its worker
    value: Any = None  # what ``fn`` returned (done jobs; None where the cluster lost it: read out_dir)
    error: str | None = None
    traceback: str | None = None


def _leftovers(out_dir: Path) -> list[Path]:
    """Temporary and replaced folders of earlier, interrupted runs of the job writing ``out_dir``."""
    if not out_dir.parent.is_dir():
        return []
    prefixes = (f".{out_dir.name}{_TMP}", f".{out_dir.name}{_OLD}")
    return [p for p in out_dir.parent.iterdir() if p.name.startswith(prefixes)]


def _move_into_place(tmp: Path, out_dir: Path) -> None:
    """Rename the finished folder ``tmp`` to ``out_dir``, replacing an unfinished one there."""
    if not out_dir.exists():
        os.replace(tmp, out_dir)
        return
    old = out_dir.with_name(f".{out_dir.name}{_OLD}{uuid.uuid4().hex[:8]}")
    os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    shutil.rmtree(old)


def run_job(fn: JobFunction, job: Job) -> JobResult:
    """Run one job: ``fn`` writes into a temporary folder that becomes ``job.out_dir`` once complete.

    A finished fit already at ``job.out_dir`` is kept (skipped: a task the cluster runs again after
    losing its worker is not redone); an unfinished folder there is replaced, a file refused. An
    exception of ``fn`` (or a folder it left incomplete) makes a failed result, not an error.
    """
    out_dir = Path(job.out_dir)
    if is_complete(out_dir):
        return JobResult(job.id, out_dir, "skipped")
    t0 = time.perf_counter()
    tmp = out_dir.with_name(f".{out_dir.name}{_TMP}{uuid.uuid4().hex[:8]}")
    try:
        if out_dir.exists() and not out_dir.is_dir():
            raise GoatlabInputError(f"{out_dir}: exists and is not a folder")
        for left in _leftovers(out_dir):
            shutil.rmtree(left, ignore_errors=True)
        tmp.mkdir(parents=True)
        value = fn(tmp, **job.args)
        if not is_complete(tmp):
            raise RuntimeError(f"{getattr(fn, '__name__', fn)} returned without writing a complete fit folder")
        _move_into_place(tmp, out_dir)
        return JobResult(job.id, out_dir, "done", time.perf_counter() - t0, value)
    except Exception as e:
        message = " ".join(f"{type(e).__name__}: {e}".split())
        return JobResult(job.id, out_dir, "failed", time.perf_counter() - t0, None, message, traceback.format_exc())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int | None) -> Iterator[Client]:
    """A client of the scheduler at ``scheduler``, or of a new local cluster of ``workers`` processes."""
    if scheduler is not None:
        if workers is not None:
            raise GoatlabInputError(f"the number of workers is the cluster's at {scheduler}; give one or the other")
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as e:
            raise GoatlabInputError(f"cannot reach the Dask scheduler at {scheduler!r} ({e})") from None
        with client:
            yield client
        return
    with local_cluster(workers) as cluster, Client(cluster) as client:
        yield client


def local_cluster(workers: int | None = None) -> LocalCluster:
    """A Dask cluster on this machine: ``workers`` single-threaded processes (default: one per core).

    It listens on 127.0.0.1 only, without the dashboard (the scheduler's health endpoint takes a free
    local port). A worker holds one job at a time, the others wait at the scheduler: a job that
    kills its worker takes no queued job down with it. Use it as a context manager; :func:`run_batch`
    makes one when given no scheduler.
    """
    n = (os.cpu_count() or 1) if workers is None else workers
    if n < 1:
        raise GoatlabInputError(f"the number of workers must be at least 1, got {n}")
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                            silence_logs=logging.ERROR)  # fmt: skip


def run_batch(
    jobs: Sequence[Job],
    fn: JobFunction,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> list[JobResult]:
    """Run the jobs whose output folder holds no finished fit yet, in parallel.

    Args:
        jobs: the batch; ids and output folders must be unique.
        fn: see :data:`JobFunction`.
        scheduler: address of a running Dask scheduler (``tcp://host:8786``); None starts a local
            cluster (one single-threaded worker process per core, on 127.0.0.1, no dashboard).
        workers: local worker processes (default: the machine's cores); only without ``scheduler``.
        progress: show a progress bar (on stdout: stderr holds nothing but a refusal).

    Returns:
        One result per job, in the order of ``jobs``.

    Raises:
        GoatlabInputError: repeated ids or output folders, an unreachable scheduler, bad ``workers``.
    """
    for what, keys in (("id", [j.id for j in jobs]), ("output folder", [Path(j.out_dir).resolve() for j in jobs])):
        dup = next((k for k, n in Counter(keys).items() if n > 1), None)
        if dup is not None:
            raise GoatlabInputError(f"two jobs have the {what} {str(dup)!r}")
    results = {j.id: JobResult(j.id, Path(j.out_dir), "skipped") for j in jobs if is_complete(j.out_dir)}
    todo = [j for j in jobs if j.id not in results]
    if todo:
        with _client(scheduler, workers) as client, tqdm(
            total=len(jobs), initial=len(results), unit="fit", disable=not progress, file=sys.stdout
        ) as bar:  # fmt: skip
            futures = {client.submit(run_job, fn, job, pure=False): job for job in todo}
            failed = 0
            for future in as_completed(futures):
                job = futures[future]
                if future.status == "finished":
                    result = future.result()
                    if result.status == "skipped":  # run again after its worker died, its result lost
                        result = dataclasses.replace(result, status="done")
                else:  # the worker died or the job was lost: the task itself failed
                    exc = future.exception() if future.status == "error" else future.status
                    result = JobResult(job.id, Path(job.out_dir), "failed", error=f"not run to its end: {exc!r}")
                future.release()  # gathered: the scheduler must not recompute it if its worker dies
                results[job.id] = result
                failed += result.status == "failed"
                bar.set_postfix(failed=failed)
                bar.update()
    return [results[j.id] for j in jobs]


@dataclasses.dataclass(frozen=True)
class ScanEntry:
    """A scan to fit, with its landmarks file and, when the dataset says, its goat, frame and splits."""

    scan: Path
    landmarks: Path | None  # None when no landmarks file lies beside the scan
    goat_id: str | None = None
    frame_id: str | None = None
    category: str | None = None  # pose category of a synthetic frame
    split: str | None = None  # "train" | "test"
    shape_split: str | None = None  # "in_shape" | "out_of_shape"

    @property
    def job_id(self) -> str:
        """``<goat>/<frame>`` for a dataset frame, else the scan's stem; also its fit folder below the output."""
        return f"{self.goat_id}/{self.frame_id}" if self.goat_id and self.frame_id else self.scan.stem


def _synthetic_scans(root: Path) -> list[ScanEntry]:
    index_path = root / "index.json"
    index = read_json_format(index_path, SYNTH_INDEX_FORMAT)
    try:
        goats = {g["id"]: g for g in index["goats"]}
        entries = []
        for fr in index["frames"]:
            folder = root / fr["path"]
            scan, lms = folder / "scan.ply", folder / "scan.landmarks.json"
            if not scan.is_file():
                raise GoatlabInputError(f"{scan}: listed in index.json but missing (made with --no-fusion?)")
            goat = goats[fr["goat"]]
            entries.append(ScanEntry(scan, lms if lms.is_file() else None, fr["goat"], fr["frame"], fr.get("category"),
                                     goat.get("split"), goat.get("shape_split")))  # fmt: skip
    except (KeyError, TypeError) as e:
        raise GoatlabInputError(f"{index_path}: malformed index (missing {e})") from None
    return entries


def _folder_scans(root: Path) -> list[ScanEntry]:
    files = sorted(
        p for p in root.iterdir()
        if p.is_file() and p.suffix.lower() in POINT_SUFFIXES and not p.name.startswith(".")
        and not p.stem.endswith(".prev")  # a version kept by an atomic write
    )  # fmt: skip
    if not files:
        raise GoatlabInputError(f"{root}: no scans in it ({', '.join(POINT_SUFFIXES)} files) and no index.json")
    dup = next((s for s, n in Counter(p.stem for p in files).items() if n > 1), None)
    if dup is not None:
        names = ", ".join(p.name for p in files if p.stem == dup)
        raise GoatlabInputError(f"{root}: two scans named {dup!r} ({names})")
    return [ScanEntry(p, lm if (lm := p.with_name(f"{p.stem}.landmarks.json")).is_file() else None) for p in files]


def discover_scans(path: str | os.PathLike) -> list[ScanEntry]:
    """The scans under ``path``: a synthetic dataset (``index.json``) or a folder of scan files.

    A synthetic dataset gives each frame's ``scan.ply`` and ``scan.landmarks.json`` with goat and
    frame ids, pose category, split and shape split, in index order. A plain folder gives its scan
    files (not searched recursively) sorted by name, each with ``<stem>.landmarks.json`` when present.

    Raises:
        GoatlabInputError: a missing folder, a broken or foreign index, a listed scan missing, a
            folder without scans, two scans with the same stem.
    """
    root = Path(path)
    if not root.is_dir():
        problem = "not a folder" if root.exists() else "folder not found"
        raise GoatlabInputError(f"{root}: {problem} (expected a dataset or a folder of scans)")
    return _synthetic_scans(root) if (root / "index.json").is_file() else _folder_scans(root)
