"""Reading goatlab's JSON files: one reader and one format-tag check, with one message each.

Every goatlab JSON file is an object with a ``format`` tag (``goatlab.fit/1``, ...). A missing or
unreadable file, invalid JSON, another kind of file and a newer version of the same kind are each
refused with one line that names the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from goatlab.io.errors import GoatlabInputError


def read_json(path: str | os.PathLike) -> Any:
    """The parsed content of a JSON file.

    Raises:
        GoatlabInputError: the file is missing, a folder, unreadable, not UTF-8 or not valid JSON.
    """
    p = Path(path)
    if not p.exists():
        raise GoatlabInputError(f"{p}: file not found")
    if not p.is_file():
        raise GoatlabInputError(f"{p}: not a file")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise GoatlabInputError(f"{p}: not a text (UTF-8) file") from None
    except json.JSONDecodeError as e:
        raise GoatlabInputError(f"{p}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    except (OSError, RecursionError) as e:
        raise GoatlabInputError(f"{p}: cannot be read ({type(e).__name__})") from None


def check_format(data: Any, expected: str, source: str | os.PathLike) -> dict[str, Any]:
    """``data`` when it is a JSON object tagged ``expected`` (``kind/version``).

    Raises:
        GoatlabInputError: naming ``source``: not an object, no tag, another kind, or another version.
    """
    if not isinstance(data, dict):
        raise GoatlabInputError(f"{source}: not a {expected} file (a JSON {_json_type(data)}, not an object)")
    fmt = data.get("format")
    kind = expected.rpartition("/")[0]
    if fmt == expected:
        return data
    if isinstance(fmt, str) and fmt.startswith(f"{kind}/"):
        raise GoatlabInputError(f"{source}: format {fmt!r} is a version this goatlab does not read (it reads {expected!r})")
    found = "no format tag" if fmt is None else f"format tag {fmt!r}"
    raise GoatlabInputError(f"{source}: not a {expected} file ({found})")


def read_json_format(path: str | os.PathLike, expected: str) -> dict[str, Any]:
    """:func:`read_json` then :func:`check_format`."""
    return check_format(read_json(path), expected, path)


def _json_type(value: Any) -> str:
    names = {list: "list", str: "string", bool: "boolean", int: "number", float: "number", type(None): "null"}
    return names.get(type(value), type(value).__name__)
