"""Where sample data lives, for the demo and the apps' defaults.

The demo frame (one synthetic Azure Kinect view of a doe, with the truth of her measurements) ships
inside the package, so ``goatlab demo`` works wherever goatlab is installed. The larger sample sets
of a clone (``sample_data/``: the synthetic capture set, the 12-frame walk) are found through the
``GOATLAB_SAMPLE_DATA`` environment variable, else beside an editable install of a clone; an
installed goatlab without them falls back (the live view renders a synthetic walk).
"""

from __future__ import annotations

import os
from pathlib import Path

# goatlab/data/demo_frame: a frame folder (depth.png, color.png, mask.png, intrinsics.json) and
# truth.json, the doe's measurements (goatlab.measurements/1) from her true rest mesh.
DEMO_FRAME = Path(__file__).resolve().parent / "data" / "demo_frame"
DEMO_SOURCE = "goat_000/standing_00/views/left"  # where the frame comes from in sample_data/synth


def sample_data_dir() -> Path | None:
    """The sample data folder: ``$GOATLAB_SAMPLE_DATA``, else a clone's ``sample_data/`` beside this
    package (an editable install), else None."""
    env = os.environ.get("GOATLAB_SAMPLE_DATA")
    if env:
        return Path(env)
    clone = Path(__file__).resolve().parents[1] / "sample_data"
    return clone if clone.is_dir() else None
