"""Names and topology of the goat rig: 41 joints, 32 annotation landmarks, part labels.

These lists are part of goatlab's file interface (``joint_names`` and landmark names are stored in
model and landmark files), so their order is fixed. The joints follow caprine anatomy, with udder joints so the
udder moves apart from the legs; the landmarks are points annotators click on scans (``_l``/``_r``: the goat's
own sides).
Frame: metres, +Z up, +X toward the head, +Y to the goat's left.
"""

from __future__ import annotations

# (name, parent); parents precede children, so index order is a valid traversal order.
_JOINTS: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None),
    ("spine_lumbar", "pelvis"),
    ("spine_thoracic", "spine_lumbar"),
    ("withers", "spine_thoracic"),
    ("belly", "spine_lumbar"),
    ("neck_base", "withers"),
    ("neck_mid", "neck_base"),
    ("head", "neck_mid"),
    ("jaw", "head"),
    ("ear_l", "head"),
    ("ear_r", "head"),
    ("tail_1", "pelvis"),
    ("tail_2", "tail_1"),
    ("tail_3", "tail_2"),
    *(
        (f"{name}_{side}", parent if parent == "withers" else f"{parent}_{side}")
        for side in ("l", "r")
        for name, parent in (
            ("scapula", "withers"),
            ("shoulder", "scapula"),
            ("elbow", "shoulder"),
            ("carpus", "elbow"),
            ("fore_fetlock", "carpus"),
            ("fore_hoof", "fore_fetlock"),
        )
    ),
    *(
        (f"{name}_{side}", parent if parent == "pelvis" else f"{parent}_{side}")
        for side in ("l", "r")
        for name, parent in (
            ("hip", "pelvis"),
            ("stifle", "hip"),
            ("hock", "stifle"),
            ("hind_fetlock", "hock"),
            ("hind_hoof", "hind_fetlock"),
        )
    ),
    ("udder", "pelvis"),
    ("udder_half_l", "udder"),
    ("teat_l", "udder_half_l"),
    ("udder_half_r", "udder"),
    ("teat_r", "udder_half_r"),
)

JOINT_NAMES: tuple[str, ...] = tuple(name for name, _ in _JOINTS)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
PARENTS: tuple[int, ...] = tuple(-1 if p is None else JOINT_INDEX[p] for _, p in _JOINTS)
NUM_JOINTS = len(JOINT_NAMES)

LANDMARK_NAMES: tuple[str, ...] = (
    # head
    "nose", "eye_l", "eye_r", "ear_base_l", "ear_base_r", "poll",
    # neck
    "throat",
    # thorax
    "withers", "brisket", "shoulder_point_l", "shoulder_point_r",
    # fore limbs
    "elbow_l", "elbow_r", "carpus_l", "carpus_r", "fore_hoof_l", "fore_hoof_r",
    # abdomen, udder
    "mid_back", "teat_l", "teat_r",
    # pelvis
    "sacrum", "hip_l", "hip_r", "pin_l", "pin_r",
    # tail
    "tail_base",
    # hind limbs
    "stifle_l", "stifle_r", "hock_l", "hock_r", "hind_hoof_l", "hind_hoof_r",
)  # fmt: skip
LANDMARK_INDEX: dict[str, int] = {name: i for i, name in enumerate(LANDMARK_NAMES)}

# Surface points the six measurements are taken between (see goatlab.measure).
MEASUREMENT_KEYPOINT_NAMES: tuple[str, ...] = (
    "shoulder_point_l", "shoulder_point_r",  # BL start (cranial edge of the shoulder joint)
    "pin_l", "pin_r",                        # BL end (caudal edge of the ischial tuberosity)
    "withers_top",                           # BH: highest point of the withers
    "sacrum_top",                            # HH: highest point of the rump
    "chest_l", "chest_r",                    # CW: body walls just behind the shoulder blades
    "hip_l", "hip_r",                        # HW: tuber coxae
    *(f"girth_{i:02d}" for i in range(12)),  # CG: ring behind the elbows, from the top, toward +Y
)  # fmt: skip
NUM_GIRTH_KEYPOINTS = 12

# Part labels stored per vertex in the model (``part_labels``), as integer codes.
PART_NAMES: tuple[str, ...] = ("body", "head", "neck", "fore_legs", "hind_legs", "udder", "tail", "ears")


def mirror_name(name: str) -> str:
    """The goat's other side: ``elbow_l`` <-> ``elbow_r``; names without a side map to themselves."""
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    return name


assert NUM_JOINTS == 41 and len(LANDMARK_NAMES) == 32
