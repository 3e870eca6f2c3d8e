"""Anatomical shape parameters of a Saanen doe and their spread in a herd.

Each parameter is a dimensionless factor (1.0 for the template's mean doe, the paper's 6-18 month
female Saanen means) except ``age_months``. Spreads follow within-herd CVs reported for other goat
populations (Moroccan, Hezhang): heights CV ~5 %, lengths and girth 6-8 %, widths 10-17 %.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class GoatAnatomy:
    """Anatomical parameters of one goat (1.0 = the template's mean doe)."""

    size: float = 1.0  # overall linear scale
    length: float = 1.0  # trunk length relative to height
    leg_length: float = 1.0  # leg length below the chest floor
    chest_depth: float = 1.0  # depth of chest and barrel
    chest_width: float = 1.0  # width of chest and barrel
    hip_width: float = 1.0  # width of the pelvis and rump
    condition: float = 1.0  # body condition: girth of trunk, neck and thighs
    neck_length: float = 1.0
    head_size: float = 1.0
    udder_size: float = 1.0  # linear scale of the udder and teats
    rump_rise: float = 1.0  # how far the rump stands above the withers

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


# Standard deviations of the factors in a herd of 6-18-month does, after the age effect on size.
ANATOMY_SD: dict[str, float] = {
    "size": 0.035,
    "length": 0.035,
    "leg_length": 0.03,
    "chest_depth": 0.04,
    "chest_width": 0.08,
    "hip_width": 0.07,
    "condition": 0.05,
    "neck_length": 0.05,
    "head_size": 0.04,
    "udder_size": 0.2,
    "rump_rise": 0.4,
}

# Growth: withers height rises ~0.9 % per month from 6 to 18 months (Wendeng and Laoshan doe
# growth figures, Chinese dairy breeds), relative to the 12-month doe the template stands for.
GROWTH_PER_MONTH = 0.009


def anatomy_for_age(age_months: float, rng: np.random.Generator) -> GoatAnatomy:
    """Draw one doe of the given age: size follows age, the rest varies independently.

    Args:
        age_months: 6 to 18.
        rng: random generator.
    """
    z = {k: rng.standard_normal() for k in ANATOMY_SD}
    growth = 1.0 + GROWTH_PER_MONTH * (age_months - 12.0)
    values = {k: 1.0 + ANATOMY_SD[k] * z[k] for k in ANATOMY_SD}
    values["size"] = growth * values["size"]
    # Body condition and udder size vary independently of age (and of each other).
    values["udder_size"] = max(0.4, values["udder_size"])
    values["rump_rise"] = max(0.0, values["rump_rise"])
    return GoatAnatomy(**values)


def sample_herd(n: int, rng: np.random.Generator) -> list[GoatAnatomy]:
    """``n`` does with ages uniform in 6-18 months."""
    return [anatomy_for_age(float(rng.uniform(6.0, 18.0)), rng) for _ in range(n)]
