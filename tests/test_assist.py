"""Assisted annotation: proposals from a few clicked landmarks land near the true ones."""

from __future__ import annotations

import numpy as np

from goatlab.annotate.scan import load_scan as load_annotation_scan
from goatlab.fit.assist import model_proposer, propose_landmarks, with_proposals
from goatlab.fit.register import Scan
from goatlab.io.landmarks import LandmarkSet, read_landmarks
from goatlab.io.meshes import load_scan
from goatlab.model import GoatModel

from conftest import REPO

SCAN_DIR = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
SEEDS = ("nose", "withers", "tail_base", "fore_hoof_l", "hind_hoof_l", "hip_l")


def test_proposals_from_six_landmarks():
    truth = read_landmarks(SCAN_DIR / "scan.landmarks.json")
    seeds = LandmarkSet([truth[n] for n in SEEDS], "m", truth.scan)
    scan = Scan.from_geometry(load_scan(SCAN_DIR / "scan.ply"), "scan.ply")
    proposals = propose_landmarks(scan, seeds, GoatModel.load())
    assert {p.name for p in proposals}.isdisjoint(SEEDS)
    assert len(proposals) == 32 - len(SEEDS)
    errors = [np.linalg.norm(p.position - truth[p.name].position) * 1000 for p in proposals
              if p.position is not None and truth[p.name].position is not None]  # fmt: skip
    # Measured: median 2.5 mm, 90th percentile 8 mm over the shipped scans (benchmarks/bench_assist.py).
    assert np.median(errors) < 8.0
    assert np.mean(np.array(errors) < 20.0) > 0.9
    done = with_proposals(seeds, proposals)
    assert set(done.names) == set(truth.names)
    # The annotation session's hook gives positions by name.
    hook = model_proposer(GoatModel.load())
    offered = hook(load_annotation_scan(SCAN_DIR / "scan.ply"), seeds)
    assert set(offered) <= set(truth.names) - set(SEEDS) and len(offered) > 20
