"""Named example poses of the goat rig (axis-angle per joint, radians, (41, 3)).

Signs in the model frame: a positive rotation about +Y swings a limb's lower end backward (-X), so
it flexes the carpus, stifle and fetlocks, while elbow and hock flex about -Y; about +Y the neck
lowers; about +Z the head turns to the goat's left.
"""

from __future__ import annotations

import numpy as np

from goatlab.model.skeleton import JOINT_INDEX, NUM_JOINTS

_POSES: dict[str, dict[str, tuple[float, float, float]]] = {
    "standing": {},
    "walking": {  # left fore and right hind in swing, the others in stance
        "shoulder_l": (0.0, -0.25, 0.0), "elbow_l": (0.0, -0.5, 0.0), "carpus_l": (0.0, 1.1, 0.0),
        "fore_fetlock_l": (0.0, 0.35, 0.0), "shoulder_r": (0.0, 0.2, 0.0),
        "hip_r": (0.0, -0.3, 0.0), "stifle_r": (0.0, 0.55, 0.0), "hock_r": (0.0, -0.6, 0.0),
        "hind_fetlock_r": (0.0, 0.35, 0.0), "hip_l": (0.0, 0.2, 0.0),
        "neck_base": (0.0, 0.15, 0.0),
    },
    "head_turning": {"neck_base": (0.0, 0.0, 0.35), "neck_mid": (0.0, 0.0, 0.35), "head": (0.0, 0.0, 0.3)},
    "looking_backward": {
        "neck_base": (0.0, 0.1, 0.6), "neck_mid": (0.0, 0.0, 0.6), "head": (0.0, 0.0, 0.5),
        "spine_thoracic": (0.0, 0.0, 0.1),
    },
    "head_lowering": {"neck_base": (0.0, 0.55, 0.0), "neck_mid": (0.0, 0.35, 0.0), "head": (0.0, 0.2, 0.0)},
}  # fmt: skip

POSE_NAMES: tuple[str, ...] = tuple(_POSES)


def example_pose(name: str) -> np.ndarray:
    """The named pose as (41, 3) axis-angle vectors (radians)."""
    if name not in _POSES:
        raise KeyError(f"unknown pose {name!r}; known: {', '.join(POSE_NAMES)}")
    pose = np.zeros((NUM_JOINTS, 3))
    for joint, aa in _POSES[name].items():
        pose[JOINT_INDEX[joint]] = aa
    return pose
