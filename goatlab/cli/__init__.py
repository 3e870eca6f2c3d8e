"""The ``goatlab`` command: parses arguments, calls the library, prints. No algorithms live here.

A user mistake (missing file, wrong units, unknown landmark ...) ends with one line on stderr and
exit status 2, never a traceback.

The commands by area, each module with its commands' arguments: :mod:`goatlab.cli.measure` (info,
measure), :mod:`goatlab.cli.capture` (synth, calibrate, fuse, synth-view), :mod:`goatlab.cli.model`
(template, register, fit-rgbd, shape-space, pictures, demo), :mod:`goatlab.cli.apps` (ui),
:mod:`goatlab.cli.landmarks` (landmarks, table, agreement), :mod:`goatlab.cli.herd` (herd); what they
share in :mod:`goatlab.cli.shared`. Building the parser imports neither torch nor trimesh: each
command imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import gc
import logging
import sys
import warnings
from collections.abc import Sequence

from goatlab.cli import apps, capture, herd, landmarks, measure, model
from goatlab.cli.shared import Parser
from goatlab.io.errors import GoatlabInputError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``goatlab`` command."""
    ap = Parser(prog="goatlab", description="3D body measurement of dairy goats.")
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = ap.add_subparsers(dest="command", required=True)
    for area in (measure, capture, model, apps, landmarks, herd):  # in the order of goatlab --help
        area.add_commands(sub)
    return ap


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status.

    A refusal is the only line on stderr. goatlab's own warnings are printed after a command that
    succeeded; third-party warnings and log lines only with ``--verbose``.
    """
    status = _main(argv)
    if argv is None:  # the process's own entry (a test passes its arguments): it exits next
        # The interpreter's last garbage collection walks every object torch and the rest created:
        # about 0.6 s of a 2-core laptop's exit, out of a cold fit-rgbd's 5 s. Frozen objects are
        # skipped; exit handlers still run.
        gc.freeze()
    return status


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    if not args.verbose:  # libraries' log lines (trimesh, dask, ...) stay quiet; goatlab's own do not
        logging.getLogger().setLevel(logging.ERROR)
        logging.getLogger("goatlab").setLevel(logging.WARNING)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            args.func(args)
        except GoatlabInputError as e:
            print(f"goatlab: error: {_one_line(e)}", file=sys.stderr)
            return 2
        except OSError as e:  # the file system refused (permissions, a full disk): the user's to fix
            where = f"{e.filename}: " if e.filename else ""
            print(f"goatlab: error: {where}{_one_line(e.strerror or e)}", file=sys.stderr)
            return 2
    for w in caught:
        if args.verbose or w.category.__module__.startswith("goatlab"):
            print(f"goatlab: warning: {_one_line(w.message)}", file=sys.stderr)
    return 0
