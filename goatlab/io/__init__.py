"""File input and output, each reader refusing a bad file in one line that names it.

- :mod:`goatlab.io.errors`: :class:`GoatlabInputError`, the user-mistake error;
- :mod:`goatlab.io.atomic`, :mod:`goatlab.io.paths`: atomic writes keeping the previous version; output
  paths checked before any work;
- :mod:`goatlab.io.jsonfile`, :mod:`goatlab.io.csvfile`: the JSON reader with its format-tag check; the CSV reader;
- :mod:`goatlab.io.meshes`: meshes and scans with units and goat-sized checks;
- :mod:`goatlab.io.landmarks`: :class:`LandmarkSet`, goatlab ``.landmarks.json`` and MeshLab ``.pp``;
  :mod:`goatlab.io.landmark_csv`, :mod:`goatlab.io.slicer_markups`: CSV and 3D Slicer ``.mrk.json``;
  :mod:`goatlab.io.landmark_formats`: the dispatcher over them, by file name.
"""

from goatlab.io.atomic import atomic_write, atomic_write_bytes, atomic_write_text, previous_version_path
from goatlab.io.errors import GoatlabInputError

__all__ = ["GoatlabInputError", "atomic_write", "atomic_write_bytes", "atomic_write_text", "previous_version_path"]
