"""What the commands share: the parser's one-line errors, argument types, the model option, stage
files, the measurement printout, and the options and recording of the herd file."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NoReturn

from goatlab.io.errors import GoatlabInputError

if TYPE_CHECKING:  # the herd and model packages are imported by the commands that use them
    from goatlab.herd.targets import HerdTarget
    from goatlab.measure.measurements import Measurements
    from goatlab.model import ModelData
    from goatlab.model.pca import ShapePrior


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def at_least(lowest: int) -> Callable[[str], int]:
    """An argparse type: an integer of at least ``lowest``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be at least {lowest}, got {value}")
        return value

    return parse


def model_data(path: str | None) -> ModelData:
    """The model of ``--model`` (None: the shipped one)."""
    from goatlab.model import DEFAULT_MODEL_PATH, load_model

    return load_model(path or DEFAULT_MODEL_PATH)


def read_stages(
    path: str, terms: Sequence[str], parameters: Sequence[str], model: str | None, solvers: Sequence[str] = ("adam",),
) -> tuple:  # fmt: skip
    """The stages of a ``--stages`` file, checked before any work (part names against the model's)."""
    from goatlab.fit.stages import check_part_names, read_stage_file

    stages = read_stage_file(path, terms, parameters, solvers)
    if any(s.part_stiffness for s in stages):
        check_part_names(stages, model_data(model).part_names, path)
    return stages


def print_measurements(m: Measurements, how: str, as_json: bool) -> None:
    """The six measurements (mm) and the ellipse girth, as a table or as JSON."""
    if as_json:
        print(json.dumps(m.to_json_dict(), indent=2))
        return
    names = {
        "body_length": "body length (BL)", "body_height": "withers height (BH)", "hip_height": "hip height (HH)",
        "chest_width": "chest width (CW)", "hip_width": "hip width (HW)", "chest_girth": "chest girth (CG, tape)",
    }  # fmt: skip
    print(f"measurements from {how} (mm):")
    for k, value in m.as_dict().items():
        print(f"  {names[k]:<24} {value:7.1f}")
    print(f"  {'chest girth (ellipse)':<24} {m.chest_girth_ellipse:7.1f}")


def add_breed_option(p: argparse.ArgumentParser) -> None:
    """``--breed NAME``: fit under that breed's shape prior (the model file's breed priors)."""
    p.add_argument("--breed", help="fit with this breed's shape prior instead of the population's (goatlab info "
                   "lists the model's breeds)")  # fmt: skip


def check_breed(args: argparse.Namespace) -> None:
    """Refuse ``--breed`` before any work when the model does not hold it (one line listing the known)."""
    if args.breed is not None:
        model_data(args.model).breed_prior(args.breed, args.model or "the shipped model")


def add_goat_prior_option(p: argparse.ArgumentParser) -> None:
    """``--no-goat-prior``: with ``--herd`` and a goat, fit under the breed's or the population's prior
    all the same (by default her own, from her records: :mod:`goatlab.herd.goat_prior`)."""
    p.add_argument("--no-goat-prior", action="store_true",
                   help="with --herd and a goat: do not fit under her own shape prior from her earlier good records "
                   "(the default), but under --breed's or the population's")  # fmt: skip


def shape_prior_for(args: argparse.Namespace, herd: HerdTarget | None, source: str | None, quiet: bool) -> ShapePrior:
    """The shape prior a fit of ``source`` runs under (:func:`goatlab.herd.goat_prior.choose_prior`):
    the goat's own from the herd file (the goat ``herd`` names for ``source``, at ``--date`` or now),
    with ``--breed``'s, else the population's, as the fallback of a goat with no usable record;
    unless ``quiet``, a note line says which and why. ``source`` None (a dataset of many goats), no
    herd or ``--no-goat-prior``: ``--breed``'s or the population's."""
    from goatlab.herd.goat_prior import choose_prior

    goat_id = None
    if herd is not None and source is not None and not args.no_goat_prior:
        goat_id = (herd.goats.get(source) or herd.rule.info_for(source)).goat_id
    choice = choose_prior(model_data(args.model), args.breed, None if herd is None else herd.path, goat_id,
                          None if herd is None else herd.when, args.model or "the shipped model")  # fmt: skip
    if choice.note is not None and not quiet:
        print(f"note: {choice.note}")
    return choice.prior


def add_result_options(p: argparse.ArgumentParser, json_help: str, stages_help: str | None = None) -> None:
    """The options a measuring command (measure, register, fit-rgbd) ends with: ``--stages FILE``
    (given its help), ``--json`` and the herd options: ``--herd DB`` and the goat's ID (typed, a
    file-name pattern, an ear-tag list)."""
    if stages_help is not None:
        p.add_argument("--stages", metavar="FILE", help=stages_help)
    p.add_argument("--json", action="store_true", help=json_help)
    g = p.add_argument_group("herd records (each measurement also goes into the herd's SQLite file)")
    g.add_argument("--herd", metavar="DB", help="the herd file (.sqlite, .sqlite3 or .db; made when new)")
    g.add_argument("--goat", metavar="ID", help="the goat's ID")
    g.add_argument("--goat-pattern", metavar="REGEX",
                   help="find the goat's ID (its group 'goat', else its first group, else the match) in the source's path")
    g.add_argument("--ear-tags", metavar="CSV", help="ear_tag,goat_id[,birth_date] list: the goat whose ear tag is "
                   "in the source's path (or the tag --goat-pattern finds)")  # fmt: skip
    g.add_argument("--date", help="when the goat was measured (YYYY-MM-DD or ISO 8601; default: now)")


def herd_target(args: argparse.Namespace, sources: Sequence[str] = (), batch: bool = False) -> HerdTarget | None:
    """The herd options checked before any work: None without ``--herd`` (refused with another herd
    option); else the :class:`~goatlab.herd.targets.HerdTarget`, the goat of each of ``sources``
    resolved (a source naming no goat is refused now)."""
    named = [o for o, v in (("--goat", args.goat), ("--goat-pattern", args.goat_pattern),
                            ("--ear-tags", args.ear_tags), ("--date", args.date)) if v is not None]  # fmt: skip
    if args.herd is None:
        if named:
            raise GoatlabInputError(f"{named[0]} is for the herd file: give --herd DB too")
        return None
    from goatlab.herd.targets import HerdTarget

    return HerdTarget.open(args.herd, args.goat, args.goat_pattern, args.ear_tags, args.date, sources, batch)


def record_in_herd(target: HerdTarget, source: str, command: str, quiet: bool, fit_dir: str | None = None,
                   measurements: Measurements | None = None, quality: dict | None = None) -> None:  # fmt: skip
    """Add one measurement to the herd file (:meth:`~goatlab.herd.targets.HerdTarget.record`) and,
    unless ``quiet``, say so."""
    record, number = target.record(source, command, fit_dir, measurements, quality)
    if not quiet:
        print(f"recorded in {target.path}: goat {record.goat_id}, {record.measured_at[:10]}, "
              f"quality {record.quality} (record {number})")  # fmt: skip
