"""``goatlab herd report|export``: a herd's measurements over time (``--herd`` on a measuring command
records them, :mod:`goatlab.cli.shared`)."""

from __future__ import annotations

import argparse
import dataclasses

from goatlab.io.errors import GoatlabInputError
from goatlab.io.paths import check_output_file


def cmd_herd_report(args: argparse.Namespace) -> None:
    from goatlab.herd import HerdDB
    from goatlab.herd.report import growth_chart

    out = check_output_file(args.out, (".png",))
    with HerdDB(args.db, create=False) as db:
        records = db.records(args.goat)
        if not records:
            known = db.goats()
            raise GoatlabInputError(f"{args.db}: no records of goat {args.goat!r} (goats: {', '.join(known[:8]) or 'none'}"
                                    f"{' ...' if len(known) > 8 else ''})")  # fmt: skip
        goat = db.goat(args.goat)
    if args.born:
        import datetime

        try:
            datetime.date.fromisoformat(args.born)
        except ValueError:
            raise GoatlabInputError(f"--born {args.born!r}: expected YYYY-MM-DD") from None
        goat = dataclasses.replace(goat, birth_date=args.born)
    growth_chart(records, goat, out)
    print(f"wrote {out}: {len(records)} measurements of goat {args.goat}")


def cmd_herd_export(args: argparse.Namespace) -> None:
    from goatlab.herd import HerdDB
    from goatlab.herd.export import export_csv

    out = check_output_file(args.csv, (".csv",))
    with HerdDB(args.db, create=False) as db:
        _, n = export_csv(db, out, args.goat)
    print(f"wrote {out}: {n} records")


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab herd report|export``."""
    p = sub.add_parser("herd", help="a herd's measurements over time: growth charts and CSV (see --herd on measure, "
                       "register, fit-rgbd)")  # fmt: skip
    herd = p.add_subparsers(dest="herd_command", required=True)
    db = argparse.ArgumentParser(add_help=False)
    db.add_argument("db", help="the herd file")
    q = herd.add_parser("report", parents=[db], help="growth charts of one goat, each measure with the breed's "
                        "reference range")  # fmt: skip
    q.add_argument("--goat", required=True, help="the goat's ID")
    q.add_argument("--out", required=True, help="the PNG to write")
    q.add_argument("--born", help="the goat's birth date (YYYY-MM-DD), if the herd file has none (from --ear-tags)")
    q.set_defaults(func=cmd_herd_report)
    q = herd.add_parser("export", parents=[db], help="the records as CSV")
    q.add_argument("--csv", required=True, metavar="OUT.csv", help="the CSV file to write")
    q.add_argument("--goat", help="one goat's records only")
    q.set_defaults(func=cmd_herd_export)
