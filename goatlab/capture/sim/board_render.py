"""A textured ChArUco board in the simulator: the plate as a scene object, and its printed face in the
colour and IR images of a render.

The ray caster gives, per pixel, the exact depth of the first hit (:mod:`goatlab.capture.sim.raycast`), so
a pixel that hits the plate's front face has the hit point ``ray * depth``; in the board frame its
(x, y) is the texture coordinate. The printed image is sampled there from a mip-map pyramid, at the
level whose texel matches the pixel's footprint on the board (no aliasing of the small marker cells
at 2 m), bilinear within the level. The albedo (black ink :data:`INK`, white paper :data:`PAPER`)
replaces the plate's colour, shaded as the ray caster shades (Lambert under its light, plus
ambient), and its near-IR reflectivity, so the IR amplitude and the depth dropout follow the print.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import trimesh

from goatlab.capture.charuco import BoardSpec, board_image
from goatlab.capture.sim.raycast import AMBIENT, LIGHT_DIRECTION, RenderedView
from goatlab.capture.sim.scene import BOARD_ID, SceneObject

INK, PAPER = 0.05, 0.88  # albedo (colour and near-IR) of the print
PLATE_RGB, PLATE_IR = (0.6, 0.6, 0.6), 0.6  # the plate's edges and back
THICKNESS_M = 0.01
_PIXELS_PER_METRE = 2000.0  # the printed image's finest level (0.5 mm texels)
_LEVELS = 7


def board_object(spec: BoardSpec, board_to_world: np.ndarray) -> SceneObject:
    """The plate (pattern plus margin, :data:`THICKNESS_M` thick, behind the printed face z = 0) as
    a scene object with id :data:`BOARD_ID`, world frame, metres."""
    w, h = spec.size
    m = spec.margin
    box = trimesh.creation.box(
        extents=(w + 2 * m, h + 2 * m, THICKNESS_M),
        transform=trimesh.transformations.translation_matrix((w / 2, h / 2, THICKNESS_M / 2)),
    )
    box.apply_transform(board_to_world)
    return SceneObject("board", box, BOARD_ID, np.array(PLATE_RGB), PLATE_IR)


@dataclasses.dataclass(eq=False)
class BoardTexture:
    """The printed face as an albedo pyramid (level k has texels of 2^k / 2000 m)."""

    spec: BoardSpec
    levels: list[np.ndarray]

    @classmethod
    def of(cls, spec: BoardSpec) -> BoardTexture:
        image = board_image(spec, _PIXELS_PER_METRE).astype(np.float32) / 255.0
        levels = [INK + (PAPER - INK) * image]
        for _ in range(_LEVELS - 1):
            levels.append(cv2.pyrDown(levels[-1]))
        return cls(spec, levels)

    def sample(self, xy: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """(M,) albedo at board points ``xy`` (M, 2) metres (board frame), each averaged over about
        ``footprint_m`` (M,) metres."""
        level = np.clip(np.floor(np.log2(np.maximum(footprint_m * _PIXELS_PER_METRE, 1.0))), 0, _LEVELS - 1).astype(int)
        out = np.empty(len(xy), np.float32)
        for k in np.unique(level):
            sel = np.flatnonzero(level == k)
            # pyrDown centres level-k texel j on finest texel 2^k j
            uv = (((xy[sel] + self.spec.margin) * _PIXELS_PER_METRE - 0.5) / 2**k).astype(np.float32)
            rows = -(-len(sel) // 1024)  # remap wants images under 32767 rows
            grid = np.zeros((rows * 1024, 2), np.float32)
            grid[: len(sel)] = uv
            grid = grid.reshape(rows, 1024, 2)
            out[sel] = cv2.remap(
                self.levels[k], grid[..., 0], grid[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            ).ravel()[: len(sel)]
        return out


def print_board(view: RenderedView, texture: BoardTexture, board_to_world: np.ndarray) -> RenderedView:
    """The render with the board's printed face in its colour and IR reflectivity (a new view; depth,
    normals and ids unchanged)."""
    cam = view.camera
    front = np.flatnonzero((view.object_id == BOARD_ID).ravel())
    rays = cam.intrinsics.pixel_rays().reshape(-1, 3)[front]
    z = view.depth.ravel()[front]
    cam_to_board = np.linalg.inv(board_to_world) @ cam.camera_to_world
    p = (rays * z[:, None]) @ cam_to_board[:3, :3].T + cam_to_board[:3, 3]
    on_face = np.abs(p[:, 2]) < 1e-4
    front, p, z = front[on_face], p[on_face], z[on_face]
    cos = np.maximum(view.cos_incidence.ravel()[front], 0.2)
    albedo = texture.sample(p[:, :2], z / cam.intrinsics.fx / np.sqrt(cos))
    light = np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)
    shade = AMBIENT + (1.0 - AMBIENT) * np.clip(view.normals.reshape(-1, 3)[front] @ light, 0.0, None)
    color = view.color.reshape(-1, 3).copy()
    color[front] = np.round(255.0 * np.clip(albedo * shade, 0.0, 1.0))[:, None].astype(np.uint8)
    ir = view.ir_reflectivity.ravel().copy()
    ir[front] = albedo
    return dataclasses.replace(
        view, color=color.reshape(view.color.shape), ir_reflectivity=ir.reshape(view.depth.shape)
    )
