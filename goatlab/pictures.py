"""Pictures of a goat model: the template from several sides, posed rigs with their skeleton, and the
six measurements drawn on the goat (headless PNGs for the docs and the demo)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh

from goatlab.measure.goat import measure_model_mesh, model_keypoints
from goatlab.measure.girth import fit_plane, girth_section
from goatlab.model.goat_model import GoatModel
from goatlab.model.model_file import ModelData
from goatlab.model.poses import POSE_NAMES, example_pose
from goatlab.render import Overlay, render

# Part colours for the part-label picture (order of PART_NAMES).
_PART_COLORS = np.array([
    [0.95, 0.93, 0.86], [0.85, 0.55, 0.45], [0.9, 0.8, 0.5], [0.45, 0.6, 0.85],
    [0.45, 0.8, 0.6], [0.95, 0.6, 0.75], [0.7, 0.5, 0.85], [0.6, 0.4, 0.3],
])  # fmt: skip


def skeleton_segments(joints: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J - 1, 2, 3) bone segments from each joint to its parent."""
    return np.array([[joints[i], joints[p]] for i, p in enumerate(parents) if p >= 0])


def posed(model: ModelData, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and joints (J, 3) of the mean goat in ``pose`` (J, 3)."""
    gm = GoatModel(model, dtype=torch.float64)
    with torch.no_grad():
        out = gm(pose=torch.as_tensor(pose, dtype=torch.float64)[None])
    return out.vertices[0].numpy(), out.joints[0].numpy()


def template_pictures(model: ModelData, out_dir: Path) -> list[Path]:
    """Side, front, top, three-quarter and part views of the template, and each example pose with
    its skeleton drawn. Returns the PNG paths."""
    v, f = model.v_template.astype(np.float64), model.f
    paths = [render(v, f, out_dir / f"template_{view}.png", view=view, title=f"goatlab template: {view}")
             for view in ("side", "front", "top", "three_quarter", "rear_quarter")]  # fmt: skip
    paths.append(render(v, f, out_dir / "template_parts.png", view="three_quarter", colors=_PART_COLORS[model.part_labels],
                        title="part labels"))  # fmt: skip
    lmk = model.landmark_positions(v)
    paths.append(render(v, f, out_dir / "template_landmarks.png", view="three_quarter",
                        overlays=[Overlay(points=lmk, point_color="red")], title="the 32 landmarks"))  # fmt: skip
    for name in POSE_NAMES:
        pv, pj = posed(model, example_pose(name))
        ov = Overlay(points=pj, point_color="darkred", segments=skeleton_segments(pj, model.parents))
        paths.append(render(pv, f, out_dir / f"pose_{name}.png", view="three_quarter", overlays=[ov], opacity=0.45,
                            title=f"pose: {name}"))  # fmt: skip
    return paths


def measurement_picture(model: ModelData, path: Path, vertices: np.ndarray | None = None) -> Path:
    """The goat with its measurement keypoints, the lines measured and the girth loop, labelled in mm."""
    v = model.v_template.astype(np.float64) if vertices is None else vertices
    m = measure_model_mesh(model, v)
    kp = model_keypoints(model, v)
    ground = v[:, 2].min()

    def foot(p: np.ndarray) -> np.ndarray:
        return np.array([p[0], p[1], ground])

    segs = [
        [kp["shoulder_point_r"], kp["pin_r"]],
        [kp["withers_top"], foot(kp["withers_top"])],
        [kp["sacrum_top"], foot(kp["sacrum_top"])],
        [kp["chest_l"], kp["chest_r"]],
        [kp["hip_l"], kp["hip_r"]],
    ]
    ring = np.stack([kp[f"girth_{i:02d}"] for i in range(12)])
    centroid, normal = fit_plane(ring)
    loop = girth_section(trimesh.Trimesh(v, model.f, process=False), centroid, normal)
    segs += [[loop[i], loop[(i + 1) % len(loop)]] for i in range(len(loop))]
    labels = [f"BL {m.body_length:.0f}", f"BH {m.body_height:.0f}", f"HH {m.hip_height:.0f}",
              f"CW {m.chest_width:.0f}", f"HW {m.hip_width:.0f}", f"CG {m.chest_girth:.0f}"]  # fmt: skip
    label_pts = np.array([
        (kp["shoulder_point_r"] + kp["pin_r"]) / 2, (kp["withers_top"] + foot(kp["withers_top"])) / 2,
        (kp["sacrum_top"] + foot(kp["sacrum_top"])) / 2, kp["chest_r"], kp["hip_r"], loop[np.argmax(loop[:, 2])],
    ])  # fmt: skip
    ov = Overlay(points=np.stack(list(kp.values())), point_color="red", segments=np.array(segs), segment_color="blue",
                 labels=labels, label_points=label_pts)  # fmt: skip
    return render(v, model.f, path, view="three_quarter", overlays=[ov], opacity=0.55, title="goatlab: body measurements (mm)")



def _depth_colormap(depth_mm: np.ndarray, near: float = 500.0, far: float = 3500.0) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of a depth image (turbo colormap, black where invalid)."""
    import cv2

    scaled = np.clip((depth_mm.astype(np.float64) - near) / (far - near), 0, 1)
    rgb = cv2.cvtColor(cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[depth_mm == 0] = 0
    return rgb


def frame_pictures(frame_dir: Path, out_dir: Path) -> list[Path]:
    """Pictures of one synthetic frame: every view's colour, depth and mask outline in a grid, and the
    fused scan beside the ground-truth surface. Returns the PNG paths."""
    import cv2

    from goatlab.capture import read_cameras, read_frame
    from goatlab.io.meshes import load_mesh

    # Everything is read before anything is written: a damaged frame leaves no half-made pictures.
    views = {cam.name: read_frame(frame_dir / "views" / cam.name) for cam in read_cameras(frame_dir / "cameras.json")}
    scan = load_mesh(frame_dir / "scan.ply", units="m")
    gt = load_mesh(frame_dir / "gt/mesh.ply", units="m")
    out_dir.mkdir(parents=True, exist_ok=True)
    tiles = []
    for name, view in views.items():
        color = view.color.copy()
        if view.mask is not None:
            edge = cv2.morphologyEx(view.mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
            color[edge] = (255, 40, 40)
        pair = np.concatenate([color, _depth_colormap(view.depth)], axis=0)
        cv2.putText(pair, name, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 0), 2)
        tiles.append(pair)
    rows = [np.concatenate(tiles[i : i + 4], axis=1) for i in range(0, len(tiles), 4)]
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
    views_png = out_dir / "views.png"
    grid = np.concatenate(rows, axis=0)
    cv2.imwrite(str(views_png), cv2.cvtColor(cv2.resize(grid, (grid.shape[1] // 2, grid.shape[0] // 2)), cv2.COLOR_RGB2BGR))
    paths = [views_png]
    for name, mesh in (("scan", scan), ("ground_truth", gt)):
        paths.append(render(mesh.vertices, mesh.faces, out_dir / f"{name}.png", view="three_quarter",
                            title=f"{frame_dir.parent.name}/{frame_dir.name}: {name.replace('_', ' ')}"))  # fmt: skip
    return paths


def fit_on_frame_picture(frame, posed: np.ndarray, faces: np.ndarray, path: Path, title: str = "") -> Path:
    """The frame's colour beside its depth, the fitted mesh's outline and surface drawn over both.

    Args:
        frame: the RGBD frame fitted (:class:`goatlab.capture.frames.RGBDFrame`).
        posed: (N, 3) fitted vertices in the camera frame, metres; faces: (F, 3).
    """
    import cv2

    uv = frame.intrinsics.project(posed)
    tri = np.round(uv[faces] * 4).astype(np.int32)
    ok = np.isfinite(uv[faces]).all(axis=(1, 2))
    cover = np.zeros(frame.depth.shape, np.uint8)
    cv2.fillPoly(cover, list(tri[ok]), 1, lineType=cv2.LINE_8, shift=2)
    cover = cv2.morphologyEx(cover, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))  # sub-pixel gaps between triangles
    edge = cv2.morphologyEx(cover, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    tiles = []
    for base in (frame.color.copy(), _depth_colormap(frame.depth)):
        tint = base.astype(np.float64)
        tint[cover > 0] = 0.6 * tint[cover > 0] + 0.4 * np.array([255, 255, 255])
        tint = tint.astype(np.uint8)
        tint[edge] = (255, 0, 200)
        tiles.append(tint)
    pic = np.concatenate(tiles, axis=1)
    if title:
        cv2.putText(pic, title, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 0), 2)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(pic, cv2.COLOR_RGB2BGR))
    return path
