"""Signed-distance primitives the template's surface is built from, with local coordinates.

Each primitive gives an approximate signed distance (metres, negative inside) and a pair of maps
between world points and normalised local coordinates. The local maps let a template vertex follow
its primitive when the anatomy changes (same local coordinates, new primitive), which is how other
goats get the template's topology (:mod:`goatlab.template.morph`).

Distances are Euclidean-exact only on the surface of spheres and circular limbs; elsewhere they are
first-order estimates (gradient magnitude between 1 and the axis ratio), good enough for meshing and
smooth blending.
"""

from __future__ import annotations

import abc
import dataclasses

import numpy as np
from scipy.interpolate import PchipInterpolator

from goatlab import tolerances as tol


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclasses.dataclass
class Primitive(abc.ABC):
    """Common fields: the bone (joint name) that carries it, a part label, a blend radius (m)."""

    bone: str
    part: str
    blend: float

    @abc.abstractmethod
    def sdf(self, p: np.ndarray) -> np.ndarray:  # (P, 3) -> (P,)
        """See the class docstring."""

    @abc.abstractmethod
    def to_local(self, p: np.ndarray) -> np.ndarray:  # (P, 3) -> (P, 3)
        """See the class docstring."""

    @abc.abstractmethod
    def from_local(self, q: np.ndarray) -> np.ndarray:  # (P, 3) -> (P, 3)
        """See the class docstring."""

    @abc.abstractmethod
    def bounds(self) -> np.ndarray:  # (2, 3) axis-aligned box enclosing the primitive
        """See the class docstring."""

    def bone_weights(self, p: np.ndarray) -> dict[str, np.ndarray]:
        """Rigid assignment of points to bones ({bone: (P,) weights summing to 1})."""
        return {self.bone: np.ones(len(p))}


@dataclasses.dataclass
class Ellipsoid(Primitive):
    """An ellipsoid with centre (3,), rotation (3, 3) whose columns are its axes, radii (3,)."""

    center: np.ndarray
    axes: np.ndarray
    radii: np.ndarray

    def to_local(self, p: np.ndarray) -> np.ndarray:
        return ((p - self.center) @ self.axes) / self.radii

    def from_local(self, q: np.ndarray) -> np.ndarray:
        return (q * self.radii) @ self.axes.T + self.center

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = self.to_local(p)
        k0 = np.linalg.norm(q, axis=-1)
        k1 = np.linalg.norm(q / self.radii, axis=-1)
        return np.where(k1 > tol.ZERO, k0 * (k0 - 1.0) / np.maximum(k1, tol.ZERO), -self.radii.min())

    def bounds(self) -> np.ndarray:
        ext = np.sqrt(((self.axes * self.radii) ** 2).sum(axis=1))
        return np.stack([self.center - ext, self.center + ext])


@dataclasses.dataclass
class Limb(Primitive):
    """A tapered segment a -> b with an elliptical cross-section and half-ellipsoid end caps.

    ``lateral`` (3,) is the direction of the first cross-section axis (made square to the segment);
    ``ra``/``rb`` (2,) are the (lateral, other) radii at a and b. ``child`` (a joint name or None):
    when set, points are assigned to ``bone`` near a and to ``child`` near b.
    """

    a: np.ndarray
    b: np.ndarray
    ra: np.ndarray
    rb: np.ndarray
    lateral: np.ndarray
    child: str | None = None

    def _frame(self) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        axis = self.b - self.a
        length = float(np.linalg.norm(axis))
        u = axis / length
        e1 = _unit(self.lateral - np.dot(self.lateral, u) * u)
        e2 = np.cross(u, e1)
        return u, length, e1, e2

    def _radii(self, t: np.ndarray) -> np.ndarray:
        tc = np.clip(t, 0.0, 1.0)[:, None]
        return (1.0 - tc) * self.ra + tc * self.rb

    def to_local(self, p: np.ndarray) -> np.ndarray:
        u, length, e1, e2 = self._frame()
        d = p - self.a
        t = d @ u / length
        r = self._radii(t)
        return np.stack([t, (d @ e1) / r[:, 0], (d @ e2) / r[:, 1]], axis=-1)

    def from_local(self, q: np.ndarray) -> np.ndarray:
        u, length, e1, e2 = self._frame()
        r = self._radii(q[:, 0])
        return self.a + q[:, :1] * length * u + (q[:, 1:2] * r[:, :1]) * e1 + (q[:, 2:3] * r[:, 1:]) * e2

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = self.to_local(p)
        _, length, _, _ = self._frame()
        r = self._radii(q[:, 0])
        rmin = r.min(axis=1)
        # Beyond an end, the axial offset is measured in units of the cap radius (a half-ellipsoid).
        over = np.where(q[:, 0] < 0, -q[:, 0], np.where(q[:, 0] > 1, q[:, 0] - 1, 0.0)) * length / rmin
        rho = np.sqrt(q[:, 1] ** 2 + q[:, 2] ** 2 + over**2)
        return (rho - 1.0) * rmin

    def bounds(self) -> np.ndarray:
        rmax = max(self.ra.max(), self.rb.max())
        lo = np.minimum(self.a, self.b) - rmax
        hi = np.maximum(self.a, self.b) + rmax
        return np.stack([lo, hi])

    def bone_weights(self, p: np.ndarray) -> dict[str, np.ndarray]:
        if self.child is None:
            return super().bone_weights(p)
        t = np.clip(self.to_local(p)[:, 0], 0.0, 1.0)
        # Hand over to the child in the last fifth of the segment (the joint region).
        w_child = np.clip((t - 0.8) / 0.2, 0.0, 1.0)
        return {self.bone: 1.0 - w_child, self.child: w_child}


@dataclasses.dataclass
class Loft(Primitive):
    """The trunk: cross-sections along +X, interpolated smoothly (PCHIP) between keyframes.

    ``keys`` (S, 5): x, top z, bottom z, half width, taper (the section's half width at height v in
    [-1, 1] is ``half_width * (1 + taper * v) * sqrt(1 - v^2)``, so taper < 0 narrows the top).
    ``spine`` is a list of (x, joint name) along the body; points are assigned to the spine joints by
    their x (linear hand-over), and the ventral part of the abdomen to ``belly``.
    """

    keys: np.ndarray
    spine: list[tuple[float, str]]
    belly: tuple[float, float, float] | None = None  # (x_min, x_max, z_max) of the ventral belly zone

    def _profile(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        k = self.keys
        xc = np.clip(x, k[0, 0], k[-1, 0])
        top, bot, hw, taper = (PchipInterpolator(k[:, 0], k[:, i])(xc) for i in range(1, 5))
        return (top + bot) / 2, (top - bot) / 2, hw, taper

    def to_local(self, p: np.ndarray) -> np.ndarray:
        x0, x1 = self.keys[0, 0], self.keys[-1, 0]
        zc, hh, hw, _ = self._profile(p[:, 0])
        s = (p[:, 0] - x0) / (x1 - x0)
        return np.stack([s, p[:, 1] / hw, (p[:, 2] - zc) / hh], axis=-1)

    def from_local(self, q: np.ndarray) -> np.ndarray:
        x0, x1 = self.keys[0, 0], self.keys[-1, 0]
        x = x0 + q[:, 0] * (x1 - x0)
        zc, hh, hw, _ = self._profile(x)
        return np.stack([x, q[:, 1] * hw, zc + q[:, 2] * hh], axis=-1)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        x0, x1 = self.keys[0, 0], self.keys[-1, 0]
        zc, hh, hw, taper = self._profile(p[:, 0])
        u = p[:, 1] / hw
        v = (p[:, 2] - zc) / hh
        vc = np.clip(v, -0.999, 0.999)
        rho = np.sqrt(v**2 + (u / (1.0 + taper * vc)) ** 2)
        d_sec = (rho - 1.0) * np.minimum(hw, hh)
        dx = np.maximum(x0 - p[:, 0], 0.0) + np.maximum(p[:, 0] - x1, 0.0)
        return np.where(dx > 0, np.sqrt(dx**2 + np.maximum(d_sec, 0.0) ** 2), d_sec)

    def bounds(self) -> np.ndarray:
        k = self.keys
        return np.array([[k[0, 0], -k[:, 3].max() * 1.6, k[:, 2].min()], [k[-1, 0], k[:, 3].max() * 1.6, k[:, 1].max()]])

    def bone_weights(self, p: np.ndarray) -> dict[str, np.ndarray]:
        xs = np.array([x for x, _ in self.spine])
        out: dict[str, np.ndarray] = {}
        for i, (_, name) in enumerate(self.spine):
            onehot = np.zeros(len(xs))
            onehot[i] = 1.0
            out[name] = np.interp(p[:, 0], xs, onehot)
        if self.belly is not None:
            bx0, bx1, bz = self.belly
            zc, hh, _, _ = self._profile(p[:, 0])
            inside = np.clip((bz - p[:, 2]) / 0.06, 0.0, 1.0) * np.interp(p[:, 0], [bx0, (bx0 + bx1) / 2, bx1], [0, 1, 0])
            out = {k: w * (1.0 - inside) for k, w in out.items()}
            out["belly"] = inside
        return out


def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields with blend radius ``k`` (metres)."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25
