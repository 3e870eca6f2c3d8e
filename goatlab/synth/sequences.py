"""Pose sequences of the paper's five categories: standing, walking, head turning, looking backward,
head lowering. Each is a short motion (consecutive frames), with per-goat amplitudes, joint ranges
kept moderate, and the goat put back on the ground in every frame.

Angles are axis-angle radians per joint (see :mod:`goatlab.model.poses` for the signs).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from goatlab.model import lbs as L
from goatlab.model.model_file import ModelData
from goatlab.model.skeleton import JOINT_INDEX, NUM_JOINTS

CATEGORIES: tuple[str, ...] = ("standing", "walking", "head_turning", "looking_backward", "head_lowering")


@dataclasses.dataclass
class PosedFrame:
    """One frame of a sequence: pose (41, 3) axis-angle, translation (3,) metres (world)."""

    pose: np.ndarray
    transl: np.ndarray


def _ease(t: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(t, 0.0, 1.0))


def _leg_angles(p: float) -> tuple[float, float]:
    """Protraction (-1 forward .. +1 back) and swing flexion (0..1) of a leg at gait phase p in [0, 1)."""
    stance = 0.62
    if p < stance:
        return -1.0 + 2.0 * float(_ease(np.array(p / stance))), 0.0
    q = (p - stance) / (1.0 - stance)
    return 1.0 - 2.0 * float(_ease(np.array(q))), float(np.sin(np.pi * q))


def _set(pose: np.ndarray, joint: str, axis: int, angle: float) -> None:
    pose[JOINT_INDEX[joint], axis] += angle


def sequence(category: str, frames: int, rng: np.random.Generator, travel_m: float = 0.4,
             cycles: float = 1.0) -> list[PosedFrame]:  # fmt: skip
    """A motion of ``frames`` frames of the given category, amplitudes drawn from ``rng``.

    Walking covers ``travel_m`` metres along the corridor, centred on the start drawn, in
    ``cycles`` gait cycles (the other categories stay in place and ignore both).

    The goat walks or stands in the corridor along +X around x = 0, heading jittered by a few degrees.
    Translations here put the pelvis's rest height unchanged; :func:`pose_goat` then sets the
    goat on the ground.
    """
    if category not in CATEGORIES:
        raise ValueError(f"unknown pose category {category!r}; known: {', '.join(CATEGORIES)}")
    heading = rng.normal(0.0, 0.08)
    x0 = rng.uniform(-0.1, 0.1)
    side = rng.choice([-1.0, 1.0])
    phase0 = rng.uniform(0.0, 1.0)
    amp = rng.uniform(0.7, 1.0)
    out = []
    for i in range(frames):
        t = i / max(frames - 1, 1)
        pose = np.zeros((NUM_JOINTS, 3))
        _set(pose, "pelvis", 2, heading)
        x = x0
        if category == "standing":  # weight shifts and a slowly moving head
            _set(pose, "neck_base", 1, 0.08 * amp * np.sin(2 * np.pi * (phase0 + 0.3 * t)))
            _set(pose, "head", 2, 0.1 * amp * np.sin(2 * np.pi * (phase0 + 0.2 * t)))
            _set(pose, "tail_1", 2, 0.2 * np.sin(2 * np.pi * (phase0 + t)))
        elif category == "walking":  # a lateral-sequence walk: LH, LF, RH, RF a quarter cycle apart
            cycle = phase0 + cycles * t
            for leg, offset in (("hind_l", 0.0), ("fore_l", 0.25), ("hind_r", 0.5), ("fore_r", 0.75)):
                prot, flex = _leg_angles((cycle + offset) % 1.0)
                s = leg[-1]
                if leg.startswith("fore"):
                    _set(pose, f"shoulder_{s}", 1, 0.22 * amp * prot)
                    _set(pose, f"elbow_{s}", 1, -0.45 * amp * flex)
                    _set(pose, f"carpus_{s}", 1, 1.0 * amp * flex)
                    _set(pose, f"fore_fetlock_{s}", 1, 0.3 * amp * flex)
                else:
                    _set(pose, f"hip_{s}", 1, 0.16 * amp * prot)
                    _set(pose, f"stifle_{s}", 1, 0.45 * amp * flex)
                    _set(pose, f"hock_{s}", 1, -0.5 * amp * flex)
                    _set(pose, f"hind_fetlock_{s}", 1, 0.3 * amp * flex)
            _set(pose, "neck_base", 1, 0.05 * np.sin(4 * np.pi * cycle))
            x = x0 - travel_m / 2 + travel_m * t
        elif category == "head_turning":
            yaw = side * amp * 0.55 * _ease(np.array(t))
            for joint, share in (("neck_base", 0.35), ("neck_mid", 0.35), ("head", 0.3)):
                _set(pose, joint, 2, float(yaw) * share)
        elif category == "looking_backward":
            yaw = side * amp * 1.5 * _ease(np.array(t))
            for joint, share in (("spine_thoracic", 0.08), ("withers", 0.08), ("neck_base", 0.32), ("neck_mid", 0.32), ("head", 0.2)):
                _set(pose, joint, 2, float(yaw) * share)
            _set(pose, "neck_base", 1, -0.1 * float(_ease(np.array(t))))
        elif category == "head_lowering":
            pitch = amp * 1.1 * _ease(np.array(t))
            for joint, share in (("neck_base", 0.55), ("neck_mid", 0.3), ("head", 0.15)):
                _set(pose, joint, 1, float(pitch) * share)
        out.append(PosedFrame(pose, np.array([x, 0.0, 0.0])))
    return out


def pose_goat(model: ModelData, rest: np.ndarray, frame: PosedFrame) -> tuple[np.ndarray, np.ndarray]:
    """Pose a goat's own rest mesh with the model's rig and set it on the ground.

    Args:
        model: the model (joint regressor, parents, weights).
        rest: (N, 3) the goat's rest-pose surface, metres.
        frame: pose and translation.

    Returns:
        vertices (N, 3) and joints (J, 3), metres, world frame, lowest point at z = 0.
    """
    v = torch.as_tensor(rest, dtype=torch.float64)[None]
    joints = L.vertices2joints(torch.as_tensor(model.J_regressor, dtype=torch.float64), v)
    rot = L.batch_rodrigues(torch.as_tensor(frame.pose, dtype=torch.float64)[None])
    posed_j, rel = L.batch_rigid_transform(rot, joints, model.parents)
    verts = L.skin_vertices(v, torch.as_tensor(model.weights, dtype=torch.float64), rel)[0].numpy()
    pj = posed_j[0].numpy()
    shift = frame.transl - np.array([0.0, 0.0, verts[:, 2].min()])
    return verts + shift, pj + shift
