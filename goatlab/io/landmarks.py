"""Landmark files: goatlab's ``*.landmarks.json`` and MeshLab PickPoints ``.pp``.

A landmark on a scan is *placed* (a surface point), *unsure* (placed, but the annotator doubts it; fits
down-weight it) or *occluded* (hidden, not placed: no position; fits leave it out). Names are the 32 of
``goatlab.model.skeleton.LANDMARK_NAMES``; readers refuse others unless ``allow_extra=True``.

JSON (``<scan stem>.landmarks.json``, or one annotator's set, see :mod:`goatlab.annotate.annotators`)::

    {"format": "goatlab.landmarks/1", "units": "m", "scan": "<file name>",
     "annotator": "anna", "review": {"by": "bob", "at": "2026-05-01T09:30:00+00:00"} | null,
     "landmarks": [{"name": "nose", "status": "placed", "source": "clicked", "position": [x, y, z]}, ...]}

An occluded landmark has ``"position": null``. Readers return metres whatever the file's units.

Provenance (added within version 1; older readers ignore the new keys, and older files read):

- ``source`` says where a landmark came from: ``"clicked"`` (placed or marked by hand),
  ``"proposed-accepted"`` (an assisted-mode proposal the annotator accepted) or ``"imported"``
  (read from another file: MeshLab, 3D Slicer, CSV, a program). A landmark without it reads as
  ``"clicked"`` (:data:`DEFAULT_SOURCE`): files written before provenance was kept came from the
  annotate app, which could not tell hand clicks from accepted proposals either.
- ``annotator`` names whose set the file is ("" or absent: not recorded).
- ``review`` is a reviewer's sign-off of the whole set (who, and when, ISO 8601 with its UTC
  offset), or null / absent when nobody has signed it off. A change to a signed-off set drops it.

MeshLab PickPoints (``.pp``)::

    <!DOCTYPE PickedPoints>
    <PickedPoints>
     <DocumentData>
      <DateTime date="..." time="..."/> <User name="..."/>
      <DataFileName name="scan.ply"/> <templateName name=""/>
     </DocumentData>
     <point x="..." y="..." z="..." active="1" name="nose"/>
    </PickedPoints>

``active="0"`` marks a landmark that is not placed (occluded; written at 0, 0, 0). PickPoints has no
"unsure" and no provenance, so goatlab adds the attributes ``goatlab_status="unsure"`` and
``goatlab_source="..."``, which MeshLab ignores; a file MeshLab wrote reads as placed / occluded
only, its landmarks ``"imported"``. Coordinates are written with Python's shortest
round-tripping float repr, so export and import are lossless. A .pp file has no unit: the reader is
told it (metres by default).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from goatlab.io.atomic import atomic_write_text
from goatlab.io.errors import GoatlabInputError
from goatlab.io.jsonfile import check_format
from goatlab.io.meshes import GOAT_EXTENT_M, UNITS_TO_METRES
from goatlab.model.skeleton import LANDMARK_NAMES

LANDMARKS_FORMAT = "goatlab.landmarks/1"
STATUSES: tuple[str, ...] = ("placed", "unsure", "occluded")
# Fit weight per status. "unsure" counts half: the annotator saw the spot but doubts it; with Gaussian
# residuals a half weight is the same as doubling the variance (sigma times 1.41).
STATUS_WEIGHTS: dict[str, float] = {"placed": 1.0, "unsure": 0.5, "occluded": 0.0}
PP_STATUS_ATTRIBUTE = "goatlab_status"
PP_SOURCE_ATTRIBUTE = "goatlab_source"
SOURCES: tuple[str, ...] = ("clicked", "proposed-accepted", "imported")
# The source of a landmark whose file does not say (files from before provenance was recorded).
DEFAULT_SOURCE = "clicked"


@dataclasses.dataclass(eq=False)
class Landmark:
    """One annotated landmark.

    Attributes:
        name: landmark name (``LANDMARK_NAMES`` unless a caller allows others).
        status: ``"placed"``, ``"unsure"`` or ``"occluded"``.
        position: (3,) float in the owning set's units, or None; None exactly when occluded.
        source: where it came from, one of :data:`SOURCES`.
    """

    name: str
    status: str = "placed"
    position: np.ndarray | None = None
    source: str = DEFAULT_SOURCE

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise GoatlabInputError(f"landmark name must be a non-empty string, got {self.name!r}")
        if self.source not in SOURCES:
            raise GoatlabInputError(
                f"landmark {self.name!r}: unknown source {self.source!r} (expected one of {', '.join(SOURCES)})"
            )
        if self.status not in STATUSES:
            raise GoatlabInputError(
                f"landmark {self.name!r}: unknown status {self.status!r} (expected one of {', '.join(STATUSES)})"
            )
        if self.status == "occluded":
            if self.position is not None:
                raise GoatlabInputError(
                    f"landmark {self.name!r} is occluded but has a position (mark it 'unsure' to keep the position)"
                )
            return
        if self.position is None:
            raise GoatlabInputError(f"landmark {self.name!r} is {self.status} but has no position")
        position = np.asarray(self.position, dtype=np.float64)
        if position.shape != (3,):
            raise GoatlabInputError(f"landmark {self.name!r}: position must be 3 numbers, got shape {position.shape}")
        if not np.isfinite(position).all():
            raise GoatlabInputError(f"landmark {self.name!r}: position has NaN or infinite values")
        self.position = position

    @property
    def is_placed(self) -> bool:
        """True for placed and unsure landmarks (those with a position)."""
        return self.position is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Landmark):
            return NotImplemented
        same_position = (self.position is None and other.position is None) or (
            self.position is not None and other.position is not None and np.array_equal(self.position, other.position)
        )
        return (self.name, self.status, self.source) == (other.name, other.status, other.source) and same_position

    def moved(self, position: np.ndarray | None, scale: float = 1.0) -> Landmark:
        """The same landmark (name, status, source) at ``position`` times ``scale`` (None stays None)."""
        return Landmark(self.name, self.status, None if position is None else np.asarray(position) * scale, self.source)


@dataclasses.dataclass(frozen=True)
class Review:
    """A reviewer's sign-off of one annotator's set on one scan.

    Attributes:
        by: the reviewer's name.
        at: when, ISO 8601 with the UTC offset (``"2026-05-01T09:30:00+00:00"``).
    """

    by: str
    at: str

    def __post_init__(self) -> None:
        if not isinstance(self.by, str) or not self.by.strip():
            raise GoatlabInputError(f"a review needs the reviewer's name, got {self.by!r}")
        try:
            when = datetime.datetime.fromisoformat(self.at) if isinstance(self.at, str) else None
        except ValueError:
            when = None
        if when is None or when.tzinfo is None:
            raise GoatlabInputError(f"review time {self.at!r} is not an ISO 8601 time with its UTC offset")

    @classmethod
    def now(cls, by: str) -> Review:
        """A sign-off by ``by`` at the present moment (UTC, whole seconds)."""
        return cls(by, datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))

    def to_json_dict(self) -> dict[str, str]:
        return {"by": self.by, "at": self.at}

    @classmethod
    def from_json(cls, data: Any) -> Review | None:
        """A review from its JSON object (None for null).

        Raises:
            GoatlabInputError: not an object with string ``by`` and ``at``, or a bad time.
        """
        if data is None:
            return None
        if not isinstance(data, dict) or not all(isinstance(data.get(k), str) for k in ("by", "at")):
            raise GoatlabInputError("'review' must be null or an object with string 'by' and 'at'")
        return cls(data["by"], data["at"])


@dataclasses.dataclass(eq=False)
class LandmarkSet:
    """The landmarks of one scan.

    Attributes:
        landmarks: the landmarks in file order, names unique.
        units: ``"m"`` or ``"mm"``, the unit of the positions.
        scan: file name of the scan the landmarks were placed on ("" if unknown).
        annotator: whose set it is ("" if not recorded).
        review: the reviewer's sign-off, or None.
    """

    landmarks: list[Landmark] = dataclasses.field(default_factory=list)
    units: str = "m"
    scan: str = ""
    annotator: str = ""
    review: Review | None = None

    def __post_init__(self) -> None:
        if self.units not in UNITS_TO_METRES:
            raise GoatlabInputError(f"unknown landmark units {self.units!r} (expected 'm' or 'mm')")
        if not isinstance(self.annotator, str):
            raise GoatlabInputError(f"the annotator must be a name (a string), got {self.annotator!r}")
        duplicates = sorted(name for name, count in Counter(self.names).items() if count > 1)
        if duplicates:
            raise GoatlabInputError(f"duplicate landmark names: {', '.join(duplicates)}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(lm.name for lm in self.landmarks)

    def __len__(self) -> int:
        return len(self.landmarks)

    def __iter__(self) -> Iterator[Landmark]:
        return iter(self.landmarks)

    def __contains__(self, name: object) -> bool:
        return any(lm.name == name for lm in self.landmarks)

    def __getitem__(self, name: str) -> Landmark:
        for lm in self.landmarks:
            if lm.name == name:
                return lm
        raise KeyError(name)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LandmarkSet):
            return NotImplemented
        mine = (self.units, self.scan, self.annotator, self.review, self.landmarks)
        return mine == (other.units, other.scan, other.annotator, other.review, other.landmarks)

    def positions(self, names: Sequence[str] = LANDMARK_NAMES) -> np.ndarray:
        """(L, 3) float positions of ``names`` in ``units``; NaN rows for occluded or absent landmarks."""
        out = np.full((len(names), 3), np.nan)
        for i, name in enumerate(names):
            if name in self and self[name].position is not None:
                out[i] = self[name].position
        return out

    def weights(self, names: Sequence[str] = LANDMARK_NAMES) -> np.ndarray:
        """(L,) float fit weights of ``names`` (:data:`STATUS_WEIGHTS`; 0 for absent landmarks)."""
        return np.array([STATUS_WEIGHTS[self[n].status] if n in self else 0.0 for n in names])

    def placed_positions(self) -> dict[str, np.ndarray]:
        """Name -> (3,) position (``units``) of every placed or unsure landmark."""
        return {lm.name: lm.position for lm in self.landmarks if lm.position is not None}

    def in_units(self, units: str) -> LandmarkSet:
        """A copy with positions converted to ``units`` (``"m"`` or ``"mm"``)."""
        if units not in UNITS_TO_METRES:
            raise GoatlabInputError(f"unknown landmark units {units!r} (expected 'm' or 'mm')")
        scale = UNITS_TO_METRES[self.units] / UNITS_TO_METRES[units]
        moved = [lm.moved(lm.position, scale) for lm in self.landmarks]
        return dataclasses.replace(self, landmarks=moved, units=units)


def check_goat_spread(landmarks: LandmarkSet, source: str | os.PathLike) -> None:
    """Refuse a set whose placed landmarks span more than a goat does (coordinates in another unit than
    the file says), or, when most are placed (three quarters, so they reach over the body), far less
    (half the smallest goat's length).

    Raises:
        GoatlabInputError: naming ``source``, with the spread found.
    """
    placed = np.array(list(landmarks.placed_positions().values()), dtype=float).reshape(-1, 3)  # (P, 3)
    if len(placed) < 2:
        return
    spread = float(np.ptp(placed, axis=0).max()) * UNITS_TO_METRES[landmarks.units]
    lo, hi = GOAT_EXTENT_M
    most = len(placed) >= 0.75 * len(LANDMARK_NAMES)
    if spread > hi or (most and spread < lo / 2):
        raise GoatlabInputError(f"{source}: its landmarks span {spread:.4g} m, but a goat is {lo}-{hi} m long: "
                                "wrong units?")  # fmt: skip


def check_landmark_names(names: Iterable[str], allow_extra: bool, source: str | os.PathLike) -> None:
    """Refuse names outside ``LANDMARK_NAMES`` unless ``allow_extra`` (the message names ``source``)."""
    unknown = [n for n in names if n not in LANDMARK_NAMES]
    if unknown and not allow_extra:
        raise GoatlabInputError(
            f"{source}: unknown landmark names {', '.join(map(repr, unknown))} "
            "(see goatlab.model.skeleton.LANDMARK_NAMES)"
        )


def _read_text(path: str | os.PathLike) -> tuple[Path, str]:
    p = Path(path)
    if not p.is_file():
        raise GoatlabInputError(f"{p}: landmarks file not found")
    try:
        return p, p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise GoatlabInputError(f"{p}: cannot read the landmarks file ({e})") from None


def _landmark_from_json(entry: Any, index: int) -> Landmark:
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise GoatlabInputError(f"landmark #{index} must be an object with a string 'name'")
    if "status" not in entry:
        raise GoatlabInputError(f"landmark {entry['name']!r} has no 'status'")
    position = entry.get("position")
    if position is not None and not (
        isinstance(position, list)
        and len(position) == 3
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in position)
    ):
        raise GoatlabInputError(f"landmark {entry['name']!r}: position must be null or a list of 3 numbers")
    source = entry.get("source", DEFAULT_SOURCE)
    return Landmark(entry["name"], entry["status"], None if position is None else np.asarray(position, float), source)


def read_landmarks(path: str | os.PathLike, allow_extra: bool = False, file_units: bool = False) -> LandmarkSet:
    """Read a ``goatlab.landmarks/1`` JSON file; positions are returned in metres (in the file's own
    units with ``file_units``, to rewrite the file as it was).

    Raises:
        GoatlabInputError: naming the file, for a missing or unreadable file, another format tag,
            unknown units / statuses / names, duplicate names, malformed or non-finite positions.
    """
    p, text = _read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise GoatlabInputError(f"{p}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    data = check_format(data, LANDMARKS_FORMAT, p)
    if not isinstance(data.get("landmarks"), list):
        raise GoatlabInputError(f"{p}: 'landmarks' must be a list")
    if "units" not in data:
        raise GoatlabInputError(f"{p}: no 'units' given (expected 'm' or 'mm')")
    scan = data.get("scan") or ""
    try:
        landmarks = [_landmark_from_json(entry, i) for i, entry in enumerate(data["landmarks"])]
        annotator = data.get("annotator") or ""
        result = LandmarkSet(landmarks, data["units"], str(scan), annotator, Review.from_json(data.get("review")))
    except GoatlabInputError as e:
        raise GoatlabInputError(f"{p}: {e}") from None
    check_landmark_names(result.names, allow_extra, p)
    return result if file_units else result.in_units("m")


def write_landmarks(path: str | os.PathLike, landmarks: LandmarkSet, keep_previous: bool = True) -> Path:
    """Write ``landmarks`` as ``goatlab.landmarks/1`` JSON in its own units, atomically.

    An existing file is kept as ``<stem>.prev<suffix>`` unless ``keep_previous`` is False.
    """
    review = None if landmarks.review is None else landmarks.review.to_json_dict()
    header = json.dumps({"format": LANDMARKS_FORMAT, "units": landmarks.units, "scan": landmarks.scan,
                         "annotator": landmarks.annotator, "review": review})
    entries = [
        json.dumps({"name": lm.name, "status": lm.status, "source": lm.source,
                    "position": None if lm.position is None else lm.position.tolist()}, allow_nan=False)
        for lm in landmarks
    ]  # fmt: skip
    # one landmark a line: readable, and a changed landmark is a one-line diff
    body = ",".join(f"\n  {entry}" for entry in entries) + ("\n" if entries else "")
    text = header[:-1] + f', "landmarks": [{body}]}}\n'
    return atomic_write_text(path, text, keep_previous)


def read_pp(path: str | os.PathLike, units: str = "m", allow_extra: bool = False) -> LandmarkSet:
    """Read a MeshLab PickPoints ``.pp`` file whose coordinates are in ``units``; returns metres.

    ``active="0"`` points read as occluded (their coordinates dropped); ``goatlab_status="unsure"``
    marks unsure ones; ``goatlab_source`` gives the source (``"imported"`` without it).

    Raises:
        GoatlabInputError: naming the file, for a missing file, broken XML, a root other than
            ``PickedPoints``, points without a name, bad numbers, unknown or duplicate names.
    """
    p, text = _read_text(path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise GoatlabInputError(f"{p}: not a readable PickPoints XML file ({e})") from None
    if root.tag != "PickedPoints":
        raise GoatlabInputError(
            f"{p}: not a MeshLab PickPoints file (root element <{root.tag}>, expected <PickedPoints>)"
        )
    data_file = root.find("DocumentData/DataFileName")
    scan = data_file.get("name", "") if data_file is not None else ""
    landmarks = []
    try:
        for i, point in enumerate(root.iter("point")):
            name = point.get("name")
            if not name:
                raise GoatlabInputError(f"point #{i} has no name")
            source = point.get(PP_SOURCE_ATTRIBUTE, "imported")
            if point.get("active", "1") == "0":
                landmarks.append(Landmark(name, "occluded", source=source))
                continue
            try:
                position = np.array([float(point.get(axis, "")) for axis in "xyz"])
            except ValueError:
                raise GoatlabInputError(f"point {name!r} needs numeric x, y and z") from None
            landmarks.append(Landmark(name, point.get(PP_STATUS_ATTRIBUTE, "placed"), position, source))
        result = LandmarkSet(landmarks, units, scan)
    except GoatlabInputError as e:
        raise GoatlabInputError(f"{p}: {e}") from None
    check_landmark_names(result.names, allow_extra, p)
    return result.in_units("m")


def write_pp(path: str | os.PathLike, landmarks: LandmarkSet, keep_previous: bool = True) -> Path:
    """Write ``landmarks`` as a MeshLab PickPoints ``.pp`` file in its own units, atomically.

    Occluded landmarks are written at 0, 0, 0 with ``active="0"``; unsure ones carry
    ``goatlab_status="unsure"``, every point its ``goatlab_source``. An existing file is kept as ``<stem>.prev<suffix>``.
    """
    now = datetime.datetime.now()
    root = ET.Element("PickedPoints")
    doc = ET.SubElement(root, "DocumentData")
    ET.SubElement(doc, "DateTime", date=now.strftime("%Y-%m-%d"), time=now.strftime("%H:%M:%S"))
    ET.SubElement(doc, "User", name="goatlab")
    ET.SubElement(doc, "DataFileName", name=landmarks.scan)
    ET.SubElement(doc, "templateName", name="")
    for lm in landmarks:
        xyz = lm.position if lm.position is not None else np.zeros(3)
        attributes = {axis: repr(float(v)) for axis, v in zip("xyz", xyz)}
        attributes.update(active="1" if lm.is_placed else "0", name=lm.name)
        if lm.status == "unsure":
            attributes[PP_STATUS_ATTRIBUTE] = "unsure"
        attributes[PP_SOURCE_ATTRIBUTE] = lm.source
        ET.SubElement(root, "point", attributes)
    ET.indent(root, space=" ")
    text = "<!DOCTYPE PickedPoints>\n" + ET.tostring(root, encoding="unicode") + "\n"
    return atomic_write_text(path, text, keep_previous)
