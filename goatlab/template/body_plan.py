"""The Saanen doe's body plan: joint positions, surface primitives and landmark probes for an anatomy.

All numbers are metres for the template's mean doe (withers 0.715 m, rump 0.740 m, oblique body
length 0.779 m, chest 0.214 m wide: the paper's 6-18-month female Saanen means; chest ~0.38 m deep, the
depth of an ellipse with the paper's 0.945 m girth and that width),
in the model frame (+Z up, +X toward the head, +Y to the goat's left, ground z = 0). The left side
is described and mirrored. :class:`~goatlab.template.anatomy.GoatAnatomy` factors bend it: the same
primitives always come out in the same order, which the shape space relies on.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from goatlab.model.skeleton import JOINT_NAMES, mirror_name
from goatlab.template.anatomy import GoatAnatomy
from goatlab.template.primitives import Ellipsoid, Limb, Loft, Primitive

# Height of the chest floor: below it the legs (and udder) stretch with ``leg_length``.
_LEG_ZONE = 0.34
# The tables below were drawn long; this fore-aft factor brings the oblique body length to 0.779 m.
_X_SCALE = 0.882


# Joints of the mean doe's left side (mirrored to the right): x, y, z metres before the anatomy's
# warp, and the share of the rump's rise that lifts it.
_JOINTS: dict[str, tuple[float, float, float, float]] = {
    "pelvis": (-0.25, 0.0, 0.63, 0.6),
    "spine_lumbar": (-0.07, 0.0, 0.645, 0.3),
    "spine_thoracic": (0.10, 0.0, 0.635, 0.0),
    "withers": (0.27, 0.0, 0.63, 0.0),
    "belly": (-0.01, 0.0, 0.45, 0.0),
    "neck_base": (0.39, 0.0, 0.61, 0.0),
    "tail_1": (-0.40, 0.0, 0.70, 1.0),
    "tail_2": (-0.425, 0.0, 0.74, 1.0),
    "tail_3": (-0.44, 0.0, 0.775, 1.0),
    "scapula_l": (0.29, 0.075, 0.62, 0.0),
    "shoulder_l": (0.375, 0.085, 0.495, 0.0),
    "elbow_l": (0.295, 0.088, 0.365, 0.0),
    "carpus_l": (0.305, 0.078, 0.195, 0.0),
    "fore_fetlock_l": (0.315, 0.075, 0.07, 0.0),
    "fore_hoof_l": (0.33, 0.075, 0.028, 0.0),
    "hip_l": (-0.27, 0.085, 0.585, 0.6),
    "stifle_l": (-0.19, 0.098, 0.41, 0.0),
    "hock_l": (-0.33, 0.085, 0.225, 0.0),
    "hind_fetlock_l": (-0.31, 0.08, 0.07, 0.0),
    "hind_hoof_l": (-0.295, 0.08, 0.028, 0.0),
}

# The trunk's cross-sections, tail to neck: x, top z, bottom z, half width, taper.
_TRUNK_KEYS = np.array([
    [-0.425, 0.675, 0.585, 0.040, -0.1],
    [-0.370, 0.710, 0.495, 0.085, 0.35],
    [-0.250, 0.717, 0.427, 0.100, 0.4],
    [-0.120, 0.717, 0.377, 0.108, 0.15],
    [0.000, 0.718, 0.332, 0.122, 0.15],
    [0.120, 0.710, 0.326, 0.116, 0.05],
    [0.220, 0.704, 0.330, 0.106, -0.15],
    [0.320, 0.702, 0.352, 0.096, -0.35],
    [0.400, 0.655, 0.405, 0.085, -0.3],
    [0.470, 0.575, 0.455, 0.048, -0.1],
])  # fmt: skip

# A point of the plan: a joint with an offset (metres of the mean doe, scaled by size), or, with no
# joint, a point of the mean plan warped by the anatomy.
_Point = tuple[str | None, tuple[float, float, float]]
_AT = (0.0, 0.0, 0.0)

# The legs, left side (mirrored), in the order their primitives are made:
#   ("limb", bone, part, blend, a, b, radii at a, radii at b, child)   tapered elliptical limb from a to b
#   ("ellipsoid", bone, part, blend, centre, radii, widened by the hips)
# Radii and blends are metres of the mean doe, scaled by size.
_LEGS: tuple[tuple, ...] = (
    ("limb", "scapula_l", "body", 0.035, ("scapula_l", (0.02, -0.02, 0.05)), ("shoulder_l", _AT), (0.022, 0.06),
     (0.035, 0.05), "shoulder_l"),
    ("limb", "shoulder_l", "fore_legs", 0.05, ("shoulder_l", _AT), ("elbow_l", _AT), (0.038, 0.046), (0.038, 0.042),
     "elbow_l"),
    ("limb", "elbow_l", "fore_legs", 0.02, ("elbow_l", _AT), ("carpus_l", _AT), (0.030, 0.034), (0.021, 0.023),
     "carpus_l"),
    ("ellipsoid", "carpus_l", "fore_legs", 0.015, ("carpus_l", _AT), (0.024, 0.023, 0.03), False),
    ("limb", "carpus_l", "fore_legs", 0.012, ("carpus_l", _AT), ("fore_fetlock_l", _AT), (0.0165, 0.0175),
     (0.0155, 0.0165), "fore_fetlock_l"),
    ("limb", "fore_fetlock_l", "fore_legs", 0.01, ("fore_fetlock_l", _AT), ("fore_hoof_l", (0.01, 0.0, 0.0)),
     (0.0175, 0.019), (0.0165, 0.0175), "fore_hoof_l"),
    ("limb", "hip_l", "hind_legs", 0.04, ("hip_l", (-0.02, -0.02, 0.04)), ("stifle_l", _AT), (0.055, 0.08),
     (0.042, 0.046), "stifle_l"),
    ("ellipsoid", "hip_l", "hind_legs", 0.05, (None, (-0.33, 0.05, 0.54)), (0.048, 0.048, 0.10), True),  # thigh's rear
    ("limb", "stifle_l", "hind_legs", 0.02, ("stifle_l", _AT), ("hock_l", _AT), (0.036, 0.048), (0.018, 0.026),
     "hock_l"),
    ("ellipsoid", "hock_l", "hind_legs", 0.012, ("hock_l", (-0.018, 0.0, 0.012)), (0.02, 0.016, 0.024), False),
    ("limb", "hock_l", "hind_legs", 0.012, ("hock_l", _AT), ("hind_fetlock_l", _AT), (0.016, 0.0175),
     (0.0155, 0.0165), "hind_fetlock_l"),
    ("limb", "hind_fetlock_l", "hind_legs", 0.01, ("hind_fetlock_l", _AT), ("hind_hoof_l", (0.01, 0.0, 0.0)),
     (0.0175, 0.019), (0.0165, 0.0175), "hind_hoof_l"),
)  # fmt: skip

# The tail's three segments: from joint, to joint (None: the tip), radius at each end (metres).
_TAIL = (("tail_1", "tail_2", 0.024, 0.019), ("tail_2", "tail_3", 0.019, 0.015), ("tail_3", None, 0.015, 0.011))

@dataclasses.dataclass
class Probe:
    """A landmark probe: the landmark is where the ray from ``origin`` along ``direction`` first
    leaves the body (origin inside the body, metres)."""

    origin: np.ndarray
    direction: np.ndarray


@dataclasses.dataclass
class BodyPlan:
    """Joints (name -> (3,) metres), surface primitives, and one probe per annotation landmark."""

    joints: dict[str, np.ndarray]
    primitives: list[Primitive]
    probes: dict[str, Probe]

    def joint_array(self) -> np.ndarray:
        """(41, 3) joints in ``JOINT_NAMES`` order."""
        return np.stack([self.joints[n] for n in JOINT_NAMES])


def _rot_from_axes(x: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose first column is ``x`` and second lies in the plane of ``y_hint``."""
    x = x / np.linalg.norm(x)
    y = y_hint - np.dot(y_hint, x) * x
    y = y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


class _Warp:
    """The anatomy's bending of the mean plan: trunk length, leg length and overall size."""

    def __init__(self, an: GoatAnatomy) -> None:
        self.an = an

    def __call__(self, p: np.ndarray | tuple[float, float, float]) -> np.ndarray:
        x, y, z = np.asarray(p, dtype=np.float64)
        lg = self.an.leg_length
        z = z * lg if z < _LEG_ZONE else z + _LEG_ZONE * (lg - 1.0)
        return self.an.size * np.array([x * _X_SCALE * self.an.length, y, z])

    def scale(self, r: float | np.ndarray) -> np.ndarray | float:
        return r * self.an.size


def body_plan(an: GoatAnatomy = GoatAnatomy()) -> BodyPlan:
    """Build the body plan of a doe with anatomy ``an``."""
    W = _Warp(an)
    s = W.scale
    cond = an.condition
    cw, hipw, cd = an.chest_width * cond, an.hip_width * cond, an.chest_depth * (1.0 + 0.5 * (cond - 1.0))
    rise = 0.025 * an.rump_rise

    # ---- joints (left side; mirrored below) ----
    J: dict[str, tuple[float, float, float]] = {
        name: (x, y, z + rise * share) for name, (x, y, z, share) in _JOINTS.items()
    }
    J["udder"] = (-0.235, 0.0, 0.40 + 0.5 * (rise - 0.025))  # hangs from the rear underline, which the rump lifts
    # Does with bigger udders stand wider behind: the hind limbs below the hip move apart.
    spread = 0.03 * max(an.udder_size - 1.0, 0.0)
    for joint in ("stifle_l", "hock_l", "hind_fetlock_l", "hind_hoof_l"):
        x, y, z = J[joint]
        J[joint] = (x, y + spread, z)
    # Limbs sit on the body wall: they follow the width of the chest (fore) and of the hips (hind).
    for joint in list(J):
        if joint.endswith("_l") and joint.split("_")[0] in ("scapula", "shoulder", "elbow", "carpus", "fore"):
            J[joint] = (J[joint][0], J[joint][1] * cw, J[joint][2])
        elif joint.endswith("_l") and joint.split("_")[0] in ("hip", "stifle", "hock", "hind"):
            J[joint] = (J[joint][0], J[joint][1] * hipw, J[joint][2])
    # Neck and head follow the neck length and head size.
    nl, hs = an.neck_length, an.head_size
    neck_dir = np.array([0.62, 0.0, 0.785])  # after _X_SCALE the neck leaves the topline at ~55 degrees
    nb = np.array(J["neck_base"])
    J["neck_mid"] = tuple(nb + neck_dir * 0.17 * nl)
    head = nb + neck_dir * 0.33 * nl
    J["head"] = tuple(head)
    face_dir = np.array([0.68, 0.0, -0.73])  # poll to muzzle, face about 47 degrees below horizontal
    J["jaw"] = tuple(head + hs * np.array([0.045, 0.0, -0.055]))
    J["ear_l"] = tuple(head + hs * np.array([0.0, 0.04, 0.045]))
    us = an.udder_size
    # The udder grows mostly in depth: between the thighs and gaskins there is little room to grow
    # in length (square root); its width follows the pelvis, like the thighs beside it.
    u3 = np.array([us**0.5, hipw, us])
    udder = np.array(J["udder"])
    J["udder_half_l"] = tuple(udder + u3 * np.array([0.0, 0.027, -0.06]))
    J["teat_l"] = tuple(udder + u3 * np.array([0.015, 0.034, -0.105]))  # the teat base

    joints: dict[str, np.ndarray] = {}
    for name, p in J.items():
        joints[name] = W(p)
        if name.endswith("_l"):
            q = W(p)
            q[1] = -q[1]
            joints[mirror_name(name)] = q
    wj = joints  # shorthand

    prims: list[Primitive] = []

    # ---- trunk ----
    keys = _TRUNK_KEYS
    top = keys[:, 1].copy()
    top[keys[:, 0] < 0.1] += rise * np.clip((0.1 - keys[keys[:, 0] < 0.1, 0]) / 0.35, 0, 1)
    # Chest depth deepens the chest and barrel, fading out over the flank (the stifles sit there).
    depth = (keys[:, 1] - keys[:, 2]) * np.interp(keys[:, 0], [-0.15, 0.0], [1.0, cd])
    bot = top - depth
    width = keys[:, 3] * np.interp(keys[:, 0], [-0.3, -0.1], [hipw, cw])
    # Warp the keyframes: x by length, z by leg length, all by size (y and width by size only).
    wk = np.array([[*W((x, 0.0, t))[[0, 2]], W((x, 0.0, b))[2], s(w), tp] for (x, t, b, w, tp) in zip(keys[:, 0], top, bot, width, keys[:, 4])])
    prims.append(
        Loft(
            bone="spine_lumbar", part="body", blend=s(0.02), keys=wk,
            spine=[(float(wj[n][0]), n) for n in ("pelvis", "spine_lumbar", "spine_thoracic", "withers")],
            belly=(float(W((-0.22, 0, 0))[0]), float(W((0.16, 0, 0))[0]), float(W((0, 0, 0.44))[2])),
        )
    )  # fmt: skip

    def limb(a, b, ra, rb, bone, part, blend, child=None, lateral=(0.0, 1.0, 0.0)) -> None:
        for side in (1.0, -1.0):
            aa, bb = np.array(a, float), np.array(b, float)
            lat = np.array(lateral, float)
            if side < 0:
                aa[1], bb[1], lat[1] = -aa[1], -bb[1], -lat[1]
            nm = bone if side > 0 else mirror_name(bone)
            ch = child if (child is None or side > 0) else mirror_name(child)
            prims.append(Limb(bone=nm, part=part, blend=blend, a=aa, b=bb, ra=np.asarray(ra, float), rb=np.asarray(rb, float), lateral=lat, child=ch))

    def ellipsoid(c, axes, radii, bone, part, blend, mirror=True) -> None:
        for side in (1.0, -1.0) if mirror else (1.0,):
            cc = np.array(c, float)
            ax = np.array(axes, float)
            if side < 0:
                cc[1] = -cc[1]
                ax[1, :] = -ax[1, :]  # reflect y of each axis
                ax[:, 1] = -ax[:, 1]  # keep a right-handed frame
            nm = bone if side > 0 else mirror_name(bone)
            prims.append(Ellipsoid(bone=nm, part=part, blend=blend, center=cc, axes=ax, radii=np.asarray(radii, float)))

    I3 = np.eye(3)

    # ---- legs ----
    def point(spec: _Point) -> np.ndarray:
        joint, offset = spec
        if joint is None:
            return W(offset)
        return wj[joint] + s(np.array(offset)) if offset != _AT else wj[joint]

    for kind, bone, part, blend, *rest in _LEGS:
        if kind == "limb":
            a, b, ra, rb, child = rest
            limb(point(a), point(b), s(np.array(ra)), s(np.array(rb)), bone, part, s(blend), child=child)
        else:
            centre, radii, hip_wide = rest
            r = s(np.array(radii)) * np.array([1.0, hipw, 1.0]) if hip_wide else s(np.array(radii))
            ellipsoid(point(centre), I3, r, bone, part, s(blend))

    # ---- hooves: two toes each, with a cleft between them ----
    pitch = _rot_from_axes(np.array([0.9, 0.0, -0.3]), np.array([0.0, 1.0, 0.0]))
    for hoof, bone in (("fore_hoof_l", "fore_hoof_l"), ("hind_hoof_l", "hind_hoof_l")):
        h = wj[hoof]
        for dy in (0.0115, -0.0115):
            c = h + s(np.array([0.014, dy, -0.007]))
            c[2] = s(0.022)  # soles on the ground
            ellipsoid(c, pitch, s(np.array([0.034, 0.0115, 0.021])), bone, "fore_legs" if "fore" in bone else "hind_legs", s(0.003))

    # ---- pelvis bones under the skin: hips (tuber coxae) and pins (tuber ischii) ----
    ellipsoid(W((-0.17, 0.107 * hipw, 0.69 + rise)), I3, s(np.array([0.05, 0.026, 0.03])), "pelvis", "body", s(0.06))
    ellipsoid(W((-0.395, 0.040 * hipw, 0.655 + rise)), I3, s(np.array([0.025, 0.02, 0.022])), "pelvis", "body", s(0.02))

    # ---- neck, head, ears ----
    nm_, hd = wj["neck_mid"], wj["head"]
    prims.append(Limb(bone="neck_base", part="neck", blend=s(0.04), a=wj["neck_base"] - s(np.array([0.05, 0.0, 0.03])), b=nm_, ra=s(np.array([0.06, 0.10])) * np.array([cond, cond]), rb=s(np.array([0.045, 0.062])) * np.array([cond, 1.0]), lateral=np.array([0.0, 1.0, 0.0]), child="neck_mid"))
    prims.append(Limb(bone="neck_mid", part="neck", blend=s(0.03), a=nm_, b=hd, ra=s(np.array([0.045, 0.062])) * np.array([cond, 1.0]), rb=s(np.array([0.04, 0.05])), lateral=np.array([0.0, 1.0, 0.0]), child="head"))
    hsz = s(hs)
    cranium = hd + hsz * np.array([0.02, 0.0, 0.02])
    prims.append(Ellipsoid(bone="head", part="head", blend=s(0.025), center=cranium, axes=_rot_from_axes(face_dir, np.array([0.0, 1.0, 0.0])), radii=hsz * np.array([0.07, 0.05, 0.058])))
    muzzle = cranium + hsz * face_dir * 0.16
    prims.append(Limb(bone="head", part="head", blend=s(0.02), a=cranium, b=muzzle, ra=hsz * np.array([0.045, 0.05]), rb=hsz * np.array([0.026, 0.032]), lateral=np.array([0.0, 1.0, 0.0])))
    prims.append(Ellipsoid(bone="head", part="head", blend=s(0.012), center=muzzle + hsz * np.array([0.0, 0.0, 0.002]), axes=_rot_from_axes(face_dir, np.array([0.0, 1.0, 0.0])), radii=hsz * np.array([0.03, 0.028, 0.032])))
    jaw = wj["jaw"]
    prims.append(Limb(bone="jaw", part="head", blend=s(0.02), a=jaw, b=muzzle + hsz * np.array([-0.005, 0.0, -0.028]), ra=hsz * np.array([0.036, 0.03]), rb=hsz * np.array([0.02, 0.016]), lateral=np.array([0.0, 1.0, 0.0])))
    ear_dir = np.array([0.30, 0.55, 0.78])
    ear_dir /= np.linalg.norm(ear_dir)
    ear_axes = _rot_from_axes(ear_dir, np.array([1.0, 0.0, 0.0]))  # width toward the front, opening forward
    ear_base = wj["ear_l"]
    ellipsoid(ear_base + hsz * ear_dir * 0.055, ear_axes, hsz * np.array([0.062, 0.028, 0.009]), "ear_l", "ears", s(0.012))

    # ---- tail ----
    tip = wj["tail_3"] + s(np.array([-0.01, 0.0, 0.035]))
    for bone, child, ra, rb in _TAIL:
        a, b = wj[bone], tip if child is None else wj[child]
        prims.append(Limb(bone=bone, part="tail", blend=s(0.015), a=a, b=b, ra=s(np.array([ra, ra * 0.8])), rb=s(np.array([rb, rb * 0.8])), lateral=np.array([0.0, 1.0, 0.0]), child=child))

    # ---- udder: a fore-aft attachment, two halves, two teats ----
    usz = s(u3)
    # The attachment keeps its top at the body wall as the udder grows (it grows downward).
    prims.append(Ellipsoid(bone="udder", part="udder", blend=s(0.03), center=wj["udder"] + s(np.array([0.0, 0.0, 0.005 - 0.045 * (us - 1.0)])), axes=I3, radii=usz * np.array([0.07, 0.045, 0.045])))
    ellipsoid(wj["udder_half_l"], I3, usz * np.array([0.058, 0.034, 0.058]), "udder_half_l", "udder", s(0.025))
    teat_top = wj["teat_l"] + usz * np.array([-0.006, -0.002, 0.025])
    limb(teat_top, wj["teat_l"] + usz * np.array([0.008, 0.003, -0.035]), s(us) * np.array([0.0125, 0.0125]), s(us) * np.array([0.0105, 0.0105]), "teat_l", "udder", s(0.012))

    # ---- landmark probes (origin inside the body, direction outward) ----
    def probe(origin, direction) -> Probe:
        d = np.asarray(direction, float)
        return Probe(np.asarray(origin, float), d / np.linalg.norm(d))

    P: dict[str, Probe] = {
        "nose": probe(muzzle, face_dir + np.array([0.3, 0.0, 0.0])),
        "eye_l": probe(cranium + hsz * face_dir * 0.05 + hsz * np.array([0.0, 0.0, 0.01]), (0.0, 1.0, 0.25)),
        "ear_base_l": probe(ear_base - hsz * np.array([0.0, 0.01, 0.0]), (0.0, 0.4, 1.0)),
        "poll": probe(hd, (-0.2, 0.0, 1.0)),
        "throat": probe(hd - hsz * np.array([0.04, 0.0, 0.05]), (0.2, 0.0, -1.0)),
        "withers": probe(W((0.26, 0.0, 0.60)), (0.0, 0.0, 1.0)),
        "brisket": probe(W((0.40, 0.0, 0.45)), (1.0, 0.0, -0.45)),
        "shoulder_point_l": probe(wj["shoulder_l"], (1.0, 0.35, 0.0)),
        "elbow_l": probe(wj["elbow_l"], (-1.0, 0.45, 0.0)),
        "carpus_l": probe(wj["carpus_l"], (1.0, 0.0, 0.0)),
        "fore_hoof_l": probe(wj["fore_hoof_l"] + s(np.array([0.01, 0.0, 0.0])), (1.0, 0.0, 0.25)),
        "mid_back": probe(W((0.02, 0.0, 0.60)), (0.0, 0.0, 1.0)),
        "teat_l": probe(wj["teat_l"], (0.0, 0.0, -1.0)),
        "sacrum": probe(W((-0.22, 0.0, 0.62 + rise)), (0.0, 0.0, 1.0)),
        "hip_l": probe(W((-0.17, 0.06 * hipw, 0.69 + rise)), (0.0, 1.0, 0.55)),
        "pin_l": probe(W((-0.38, 0.040 * hipw, 0.655 + rise)), (-1.0, 0.25, 0.0)),
        "tail_base": probe(wj["tail_1"], (0.0, 0.0, 1.0)),
        "stifle_l": probe(wj["stifle_l"], (1.0, 0.6, 0.0)),
        "hock_l": probe(wj["hock_l"], (-1.0, 0.0, 0.15)),
        "hind_hoof_l": probe(wj["hind_hoof_l"] + s(np.array([0.01, 0.0, 0.0])), (1.0, 0.0, 0.25)),
    }
    for name in list(P):
        if name.endswith("_l"):
            o, d = P[name].origin.copy(), P[name].direction.copy()
            o[1], d[1] = -o[1], -d[1]
            P[mirror_name(name)] = Probe(o, d)
    return BodyPlan(joints=joints, primitives=prims, probes=P)
