"""``goatlab landmarks export|import|sign-off``, ``table`` and ``agreement``: landmark exchange, review and
the dataset's tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from goatlab.io.errors import GoatlabInputError, naming
from goatlab.io.paths import check_output_file


def _landmarks_of(source: str, annotator: str | None):
    """The landmark set named on the command line: a scan's (its own, or ``annotator``'s), or a file."""
    from goatlab.annotate.annotators import load_annotator_set
    from goatlab.io.landmark_formats import read_landmark_file
    from goatlab.io.meshes import POINT_SUFFIXES

    p = Path(source)
    if p.suffix.lower() in POINT_SUFFIXES:
        if not p.is_file():
            raise GoatlabInputError(f"{p}: no such scan")
        return load_annotator_set(p, annotator)
    if annotator is not None:
        raise GoatlabInputError(f"{p}: --annotator picks a set of a scan; give the scan, not a landmark file")
    return read_landmark_file(p)


def cmd_landmarks_export(args: argparse.Namespace) -> None:
    from goatlab.io.landmark_formats import FORMAT_SUFFIXES, landmark_format_of, write_landmarks_any

    out = check_output_file(args.out)
    fmt = landmark_format_of(out)
    if args.format and args.format != fmt:
        raise GoatlabInputError(f"{out}: a {args.format} file ends in {FORMAT_SUFFIXES[args.format]}")
    if out.resolve() == Path(args.source).resolve():
        raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    landmarks = _landmarks_of(args.source, args.annotator)
    write_landmarks_any(out, landmarks, fmt, units=args.units, coordinate_system=args.coordinate_system)
    placed = sum(lm.is_placed for lm in landmarks)
    print(f"wrote {out}: {len(landmarks)} landmarks ({placed} with a position) as {fmt}")


def cmd_landmarks_import(args: argparse.Namespace) -> None:
    import dataclasses

    from goatlab.annotate.dataset import check_annotator_name
    from goatlab.annotate.scan import check_on_scan, load_scan
    from goatlab.io.landmark_formats import read_landmark_file
    from goatlab.io.landmarks import check_goat_spread, write_landmarks

    out = check_output_file(args.out, (".json",))
    if out.name.endswith(".mrk.json"):
        raise GoatlabInputError(f"{out}: the import writes goatlab JSON (.landmarks.json), not a Slicer file")
    inputs = [Path(args.file)] + ([Path(args.scan)] if args.scan else [])
    if any(out.resolve() == i.resolve() for i in inputs):
        raise GoatlabInputError(f"{out}: refusing to overwrite an input file")
    if args.annotator is not None:
        check_annotator_name(args.annotator)
    landmarks = read_landmark_file(args.file)
    units = "m"
    if args.scan:
        scan = load_scan(args.scan)
        check_on_scan(scan, landmarks, args.file)
        landmarks, units = dataclasses.replace(landmarks, scan=scan.path.name), scan.units
    else:  # on a scan, check_on_scan holds them to it; alone, at least to a goat's size
        check_goat_spread(landmarks, args.file)
    if args.annotator is not None:
        landmarks = dataclasses.replace(landmarks, annotator=args.annotator)
    write_landmarks(out, landmarks.in_units(units))
    print(f"wrote {out}: {len(landmarks)} landmarks from {args.file}" + (f", checked on {args.scan}" if args.scan else ""))


def cmd_landmarks_sign_off(args: argparse.Namespace) -> None:
    from goatlab.annotate.review import sign_off

    signed = sign_off(args.landmarks, args.reviewer)
    print(f"{args.landmarks}: signed off by {signed.review.by} at {signed.review.at}")


def cmd_table(args: argparse.Namespace) -> None:
    from goatlab.annotate.table import dataset_rows, write_table

    out = check_output_file(args.out, (".csv",))
    rows, skipped = dataset_rows(args.dataset, args.fits)
    if not rows:
        raise GoatlabInputError(f"{args.dataset}: no scan has a landmark set yet (nothing to tabulate)")
    write_table(out, rows)
    measured = sum(bool(r.measured_from) for r in rows)
    print(f"wrote {out}: {len(rows)} landmark sets of {len({r.scan for r in rows})} scans"
          + (f", {measured} with a fit's measurements" if args.fits else ""))  # fmt: skip
    for s in skipped:
        print(f"  skipped: {s}")


def cmd_agreement(args: argparse.Namespace) -> None:
    from goatlab.annotate.agreement import agreement, dataset_sets, format_report

    if args.outlier_mm <= 0 or args.outlier_factor <= 0:
        raise GoatlabInputError("--outlier-mm and --outlier-factor must be positive")
    sets, skipped = dataset_sets(args.dataset)
    with naming(args.dataset):
        report = agreement(sets, args.outlier_mm, args.outlier_factor, skipped=skipped)
    print(json.dumps(report.to_json_dict(), indent=1) if args.json else format_report(report))


def add_commands(sub: argparse._SubParsersAction) -> None:
    """``goatlab landmarks export|import|sign-off``, ``table`` and ``agreement``."""
    from goatlab.io.landmark_formats import LANDMARK_FORMATS

    p = sub.add_parser("landmarks", help="export, import and sign off landmark sets (Slicer .mrk.json, CSV, .pp, JSON)")
    lm = p.add_subparsers(dest="landmarks_command", required=True)
    q = lm.add_parser("export", help="write a scan's landmarks (or a landmark file) as .mrk.json, .csv, .pp or JSON")
    q.add_argument("source", help="a scan (its <stem>.landmarks.json, or --annotator's set) or a landmark file")
    q.add_argument("--out", required=True, help="the file to write: .mrk.json (3D Slicer), .csv, .pp or .landmarks.json")
    q.add_argument("--format", choices=LANDMARK_FORMATS, help="check that --out is of this format (default: by its name)")
    q.add_argument("--annotator", help="export this annotator's own set of the scan")
    q.add_argument("--units", choices=["mm", "m"], default="mm", help="units of CSV, .pp and JSON (.mrk.json is mm)")
    q.add_argument("--coordinate-system", choices=["LPS", "RAS"], default="LPS",
                   help="Slicer's frame for .mrk.json: LPS (default) puts the points on the scan as Slicer reads a "
                   "mesh file; RAS negates x and y")  # fmt: skip
    q.set_defaults(func=cmd_landmarks_export)
    q = lm.add_parser("import", help="read a .mrk.json, .csv, .pp or JSON landmark file into goatlab JSON")
    q.add_argument("file", help="the landmark file (.mrk.json, .csv, .pp in metres, .landmarks.json)")
    q.add_argument("--out", required=True, help="the .landmarks.json to write (an existing one is kept as .prev.json)")
    q.add_argument("--scan", help="check that the points lie on this scan, name it in the file and write its units")
    q.add_argument("--annotator", help="record this annotator as the set's owner")
    q.set_defaults(func=cmd_landmarks_import)
    q = lm.add_parser("sign-off", help="record a reviewer's sign-off (who, now) of a finished landmark set")
    q.add_argument("landmarks", help="the .landmarks.json (a scan's own, or <stem>.annotators/<name>.landmarks.json)")
    q.add_argument("--reviewer", required=True, help="the reviewer's name")
    q.set_defaults(func=cmd_landmarks_sign_off)

    p = sub.add_parser("table", help="one CSV of a dataset's landmark sets (every annotator's) and measurements")
    p.add_argument("dataset", help="a dataset or folder of scans")
    p.add_argument("--out", required=True, help="the CSV to write")
    p.add_argument("--fits", help="the scans' registrations (register DATASET --out FITS): their six measurements")
    p.set_defaults(func=cmd_table)

    from goatlab.annotate.agreement import DEFAULT_OUTLIER_FACTOR, DEFAULT_OUTLIER_MM

    p = sub.add_parser("agreement", help="inter-annotator distance per landmark (mean, 95th percentile, mm) and outliers")
    p.add_argument("dataset", help="a dataset or folder of scans (each annotator's set in <scan stem>.annotators/)")
    p.add_argument("--outlier-mm", type=float, default=DEFAULT_OUTLIER_MM,
                   help="a position is an outlier farther than this from its scan's median position ...")
    p.add_argument("--outlier-factor", type=float, default=DEFAULT_OUTLIER_FACTOR,
                   help="... and farther than this times the landmark's median deviation over the dataset")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_agreement)
