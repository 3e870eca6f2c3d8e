"""The landmarks file an annotation session autosaves, guarded against a second writer.

Two sessions never silently overwrite each other:

- a lock file beside the scan (:mod:`goatlab.annotate.lock`) refuses a second session while the
  first is alive;
- before every save the file's hash is compared with the one this session last read or wrote, so an
  edit made underneath (a script, a colleague without goatlab's lock, a restored backup) refuses the
  save instead of being lost.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

from goatlab.annotate.lock import ScanLock, lock_path_for
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import LandmarkSet, read_landmarks, write_landmarks


class ConcurrentEditError(GoatlabInputError):
    """The landmarks file changed on disk since this session read or wrote it."""


def file_hash(path: Path) -> str | None:
    """The SHA-256 (hex) of a file's bytes, None when there is no file."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


class SavedSet:
    """One landmarks file as a session last read or wrote it, with the scan's lock while it is open.

    Args:
        path: the landmarks file (it may not exist yet).
        holder: the name for the lock (None: the login name).
        max_lock_age_h: hours after which another session's lock counts as stale.
        lock: take the lock file (:func:`~goatlab.annotate.lock.lock_path_for`); its folder is made.

    Raises:
        ScanLockedError: another live session holds the lock.
    """

    def __init__(self, path: Path, holder: str | None, max_lock_age_h: float, lock: bool) -> None:
        self.path = path
        if lock:
            path.parent.mkdir(parents=True, exist_ok=True)  # an annotator's first set
        self._lock = ScanLock(lock_path_for(path), holder, max_lock_age_h).acquire() if lock else None
        self.sha256: str | None = None  # of the file as last read or written; None: no file
        self.last_saved: float | None = None  # seconds since the epoch

    def read(self) -> LandmarkSet | None:
        """The file's landmarks (metres), None when there is no file; remembers its hash and time."""
        self.sha256 = file_hash(self.path)
        if self.sha256 is None:
            return None
        self.last_saved = self.path.stat().st_mtime
        return read_landmarks(self.path)

    def save(self, landmarks: LandmarkSet) -> None:
        """Write ``landmarks`` (in the units to keep), atomically, the version it replaces kept as
        ``<stem>.prev.json``.

        Raises:
            ConcurrentEditError: the file changed on disk since it was last read or written here;
                nothing is written then.
        """
        if self._lock is not None:
            self._lock.refresh()
        if file_hash(self.path) != self.sha256:
            raise ConcurrentEditError(
                f"{self.path}: changed on disk since this session read it (another annotator or "
                "program?); this change was not saved and the file was left as it is. Reopen the scan."
            )
        write_landmarks(self.path, landmarks)
        self.sha256 = file_hash(self.path)
        self.last_saved = time.time()

    def close(self) -> None:
        """Release the lock (the landmarks are saved already)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None
