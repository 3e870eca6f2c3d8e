"""A lock file beside a scan, so that two annotators never edit the same scan's landmarks at once.

The lock (``<scan stem>.landmarks.lock`` beside ``<scan stem>.landmarks.json``) is a small JSON file
``{"format": "goatlab.lock/1", "holder", "host", "pid", "time", "token"}`` created exclusively
(``O_CREAT | O_EXCL``; atomic on local disks and on NFS v3+). A lock is *stale*, and taken over with
a warning, when its process is gone (same host, pid not alive) or when it has not been refreshed
for ``max_age_h`` hours (an annotator who left a browser open overnight; a crashed machine on the
farm network). The holder refreshes it on every save, and checks before saving that it still
holds it: a session whose stale lock was taken over cannot save any more.
"""

from __future__ import annotations

import datetime
import getpass
import json
import logging
import os
import socket
import time
import uuid
from pathlib import Path

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import read_json_format

log = logging.getLogger(__name__)

LOCK_FORMAT = "goatlab.lock/1"
DEFAULT_MAX_AGE_H = 12.0
# A lock file that cannot be read yet may be one being written this instant: younger than this
# (seconds) it counts as held.
_UNREADABLE_GRACE_S = 10.0


class ScanLockedError(GoatlabInputError):
    """The scan is being annotated by someone else (the message says who, where and since when)."""


def lock_path_for(landmarks_path: str | os.PathLike) -> Path:
    """The lock file guarding a landmarks file: ``scan.landmarks.json`` -> ``scan.landmarks.lock``."""
    p = Path(landmarks_path)
    return p.with_name(p.name.removesuffix(".json") + ".lock")


def default_holder() -> str:
    """The user name to record as the lock's holder."""
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "unknown"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def read_lock(path: str | os.PathLike) -> dict | None:
    """The lock file's fields, or None when it is absent or unreadable."""
    try:
        return read_json_format(path, LOCK_FORMAT)
    except GoatlabInputError:  # absent, half-written or foreign: no lock to honour
        return None


def describe_lock(info: dict) -> str:
    """``"anna on barn-pc (pid 4242) since 2026-05-01 09:30"``."""
    since = datetime.datetime.fromtimestamp(float(info.get("time", 0))).strftime("%Y-%m-%d %H:%M")
    return f"{info.get('holder', '?')} on {info.get('host', '?')} (pid {info.get('pid', '?')}) since {since}"


def is_stale(info: dict, max_age_h: float = DEFAULT_MAX_AGE_H, now: float | None = None) -> bool:
    """Whether a lock's holder is gone: its process has died on this host, or it is too old."""
    now = time.time() if now is None else now
    if now - float(info.get("time", 0)) > max_age_h * 3600.0:
        return True
    return info.get("host") == socket.gethostname() and not _pid_alive(int(info.get("pid", -1)))


class ScanLock:
    """An exclusive lock on one landmarks file.

    Args:
        path: the lock file (see :func:`lock_path_for`).
        holder: who holds it (shown to whoever is refused).
        max_age_h: age (hours since the last refresh) after which a lock counts as stale.
    """

    def __init__(
        self, path: str | os.PathLike, holder: str | None = None, max_age_h: float = DEFAULT_MAX_AGE_H
    ) -> None:
        self.path = Path(path)
        self.holder = holder or default_holder()
        self.max_age_h = max_age_h
        self.token = uuid.uuid4().hex

    def _fields(self) -> dict:
        return {"format": LOCK_FORMAT, "holder": self.holder, "host": socket.gethostname(), "pid": os.getpid(),
                "time": time.time(), "token": self.token}  # fmt: skip

    def acquire(self) -> ScanLock:
        """Take the lock, taking over a stale one.

        Raises:
            ScanLockedError: another session holds it (its holder, host, pid and time named).
        """
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            info = read_lock(self.path)
            if info is None:
                try:
                    age = time.time() - self.path.stat().st_mtime
                except FileNotFoundError:  # released meanwhile
                    return self.acquire()
                if age < _UNREADABLE_GRACE_S:
                    raise ScanLockedError(f"{self.path}: another session is opening this scan; try again") from None
                log.warning("%s: unreadable lock file, taking it over", self.path)
            elif not is_stale(info, self.max_age_h):
                raise ScanLockedError(
                    f"{self.path}: this scan is being annotated by {describe_lock(info)}; "
                    "open another scan, or ask them to close it"
                ) from None
            else:
                log.warning("%s: taking over the stale lock of %s", self.path, describe_lock(info))
            atomic_write_text(self.path, json.dumps(self._fields()) + "\n", keep_previous=False)
            if not self.held():  # someone else took it over in the same instant
                raise ScanLockedError(f"{self.path}: another session took this scan over just now") from None
            return self
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(json.dumps(self._fields()) + "\n")
        return self

    def held(self) -> bool:
        """Whether the lock file is still this lock's (not released, not taken over)."""
        info = read_lock(self.path)
        return info is not None and info.get("token") == self.token

    def refresh(self) -> None:
        """Renew the lock's time (called on every save).

        Raises:
            ScanLockedError: the lock was taken over (it had gone stale) or removed.
        """
        if not self.held():
            info = read_lock(self.path)
            who = describe_lock(info) if info else "nobody (the lock file was removed)"
            raise ScanLockedError(f"{self.path}: this session no longer holds the scan's lock (now held by {who})")
        atomic_write_text(self.path, json.dumps(self._fields()) + "\n", keep_previous=False)

    def release(self) -> None:
        """Remove the lock file if it is still this lock's."""
        if self.held():
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> ScanLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
