"""File input and output: atomic writes, scans with units, landmark files."""

from goatlab.io.atomic import atomic_write, atomic_write_bytes, atomic_write_text, previous_version_path
from goatlab.io.errors import GoatlabInputError

__all__ = ["GoatlabInputError", "atomic_write", "atomic_write_bytes", "atomic_write_text", "previous_version_path"]
