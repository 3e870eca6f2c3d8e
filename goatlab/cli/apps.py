"""``goatlab ui APP``: the browser apps, found through entry points."""

from __future__ import annotations

import argparse

from goatlab.io.errors import GoatlabInputError


def cmd_ui(args: argparse.Namespace) -> None:
    from importlib.metadata import entry_points

    # Apps are found through entry points (pyproject's "goatlab.apps"): the library never imports
    # goatlab.ui. Each entry point is a function with typed arguments, run through tyro.
    apps = {ep.name: ep for ep in entry_points(group="goatlab.apps")}
    if args.app is None:
        print("goatlab ui APP [--help] ...; apps: " + ", ".join(sorted(apps)))
        return
    if args.app not in apps:
        raise GoatlabInputError(f"unknown app {args.app!r} (apps: {', '.join(sorted(apps))})")
    try:
        app_main = apps[args.app].load()
    except ModuleNotFoundError as e:
        raise GoatlabInputError(f"app {args.app!r} is not part of this installation ({e.name} is missing)") from None
    import tyro

    tyro.cli(app_main, args=args.args, prog=f"goatlab ui {args.app}")


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab ui``."""
    p = sub.add_parser("ui", help="the browser apps (annotate, rig, ...; `goatlab ui APP --help`), on 127.0.0.1")
    p.add_argument("app", nargs="?", help="the app (annotate, rig, ...)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="the app's own arguments")
    p.set_defaults(func=cmd_ui)
