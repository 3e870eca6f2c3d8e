"""Calibrate a multi-Kinect rig from recordings of a ChArUco board carried through the corridor.

1. **Intrinsics** come from each recording's calibration attachment (the reader undistorts the depth
   and IR images to the pinhole camera of :attr:`Recording.intrinsics`).
2. **Board views**: every frame's IR image is searched for the board (:mod:`goatlab.capture.charuco`);
   frames of different cameras are matched in time (:mod:`goatlab.capture.sync`), so a synchronised
   capture in which two cameras see the board gives their relative pose.
3. **Pose graph**: cameras are nodes, shared board views edges. A camera that never sees the board, or
   groups of cameras that share no view, are refused. The relative poses are chained along the
   maximum spanning tree (most shared views) from the camera with the most views, then refined
   jointly with the board poses by bundle adjustment (SciPy's ``least_squares``, robust Huber loss,
   sparse Jacobian), minimising the corners' reprojection error.
4. **Multi-way ICP** on the static scene each camera sees (its median depth, the board gone from
   it): Open3D's point-to-plane ICP between every pair of cameras, on the floor of each scene
   (:func:`floor_cloud`), from the bundle-adjusted poses. Each pair's ICP step is kept only
   in the directions the planes pin down (the eigenvectors of its point-to-plane information above
   :data:`BOARD_INFO`: a floor alone fixes height, roll and pitch, not a slide or turn on it), and
   goes back into the bundle adjustment as a weighted constraint, so board and planes are fitted
   together. (Open3D's pose-graph optimisation over the same edges gave 0.5-1 degree errors on the
   simulated rig, with the ICP edges' information rank-deficient; the joint least squares gives
   0.08-0.1 degrees where the board alone gives 0.12-0.14.)
5. **World frame**: the floor of the merged static scene (:func:`goatlab.capture.ground.fit_ground_plane`,
   its normal within 30 degrees of the cameras' mean up): z = 0 there, +Z up. +X is the direction the
   board travelled (the first principal axis of its path on the floor, signed from first to last
   view), the origin the floor point below the path's middle.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import av
import networkx as nx
import numpy as np
import open3d as o3d
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.capture.background import median_depth
from goatlab.capture.cameras import Camera, Intrinsics
from goatlab.capture.charuco import BoardDetection, BoardSpec, board_pose, detect_board
from goatlab.capture.ground import NoGroundPlane, fit_ground_plane
from goatlab.capture.recording import Recording, open_recording
from goatlab.capture.rig import Rig
from goatlab.capture.sync import DEFAULT_TOLERANCE_S, SyncReport, synchronise
from goatlab.io.errors import GoatlabInputError

BACKGROUND_FRAMES = 31  # at most this many frames, evenly spread, make each camera's static scene
ICP_VOXEL_M = 0.01
ICP_DEPTH_MAX_M = 4.0
ICP_MIN_FITNESS = 0.1  # share of a camera's static points that must find a partner in the other's
ICP_MAX_TURN = np.radians(1.0)  # an ICP that turns a pair further than this (rad) is not trusted
POINT_SIGMA_M = 0.0025  # per-point uncertainty of the thinned planes (noise, normals, correlation): weighs ICP
CORNER_SIGMA_PX = 0.2  # a detected board corner's uncertainty
BOARD_INFO = 1e6  # ICP keeps the directions it knows to better than 1 mm (or 1 mrad)
RESIDUAL_RADIUS_M = 0.01  # point pairs closer than this count in the point-to-plane residual
PLANE_MIN_POINTS = 750  # ICP needs this many thinned floor points in both cameras
PLANE_VOXEL_M = 0.02  # the planes are thinned to this for ICP


@dataclasses.dataclass(frozen=True)
class PairResidual:
    """The static scenes of two cameras after calibration: RMS point-to-plane distance (mm) of the
    ``points`` of ``cameras[1]`` within 1 cm of ``cameras[0]``'s surface."""

    cameras: tuple[str, str]
    rms_mm: float
    points: int


@dataclasses.dataclass(eq=False)
class Calibration:
    """What :func:`calibrate` found.

    Attributes:
        rig: the cameras in the world frame, with the figures below under ``calibration``.
        sync: how the recordings' frames matched.
        board_views: camera -> frames in which the board was found.
        shared_views: (camera, camera) -> synchronised captures in which both saw it.
        reprojection_px: camera -> RMS reprojection error of the board corners after adjustment.
        icp: pairwise residuals after the multi-way ICP (pairs whose scenes overlap).
        icp_moved: camera -> how far the ICP moved it from the board-only solution ((deg, mm)).
    """

    rig: Rig
    sync: SyncReport
    board_views: dict[str, int]
    shared_views: dict[tuple[str, str], int]
    reprojection_px: dict[str, float]
    icp: list[PairResidual]
    icp_moved: dict[str, tuple[float, float]]


def camera_names(paths: Sequence[str | os.PathLike]) -> list[str]:
    """Each recording's camera name (its file name without ``.mkv``); refuses two of the same name."""
    names = [Path(p).stem for p in paths]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise GoatlabInputError(
            f"{paths[names.index(dup[0])]}: two recordings of camera {dup[0]!r} (a camera is named by its file name)"
        )
    return names


def device_serial(path: str | os.PathLike) -> str:
    """The recording's ``K4A_DEVICE_SERIAL_NUMBER`` tag ('' when it has none)."""
    with av.open(str(path)) as c:
        return str(c.metadata.get("K4A_DEVICE_SERIAL_NUMBER", ""))


def _pose(rvec_t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rvec_t[:3]).as_matrix()
    m[:3, 3] = rvec_t[3:]
    return m


def _vec(pose: np.ndarray) -> np.ndarray:
    return np.r_[Rotation.from_matrix(pose[:3, :3]).as_rotvec(), pose[:3, 3]]


def _angle_deg(rot: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(rot).as_rotvec())))


def _read(rec: Recording, spec: BoardSpec) -> tuple[dict[int, BoardDetection], np.ndarray]:
    """The board detections (frame index -> detection) and the median depth of a recording."""
    n = len(rec)
    keep = set(np.linspace(0, n - 1, min(n, BACKGROUND_FRAMES)).round().astype(int).tolist())
    detections, depths = {}, []
    for f in rec:
        if f.ir is None:
            raise GoatlabInputError(f"{rec.path}: no IR track: the board is found in the IR images")
        d = detect_board(f.ir, spec)
        if d is not None:
            detections[f.index] = d
        if f.index in keep:
            depths.append(f.frame.depth)
    return detections, median_depth(depths)


def _refuse_unconnected(
    names: list[str], graph: nx.Graph, views: dict[str, int], sync: SyncReport, spec: BoardSpec, paths: dict[str, str]
) -> None:
    board = (
        f"the {spec.squares[0]}x{spec.squares[1]} ChArUco board ({spec.dictionary}, {1e3 * spec.square:g} mm squares)"
    )
    if not any(views.values()):
        raise GoatlabInputError(
            f"{board} is never seen in any of the {len(names)} recordings ({', '.join(paths[n] for n in names)})"
        )
    for n in names:
        if views[n] == 0:
            raise GoatlabInputError(f"{paths[n]}: {board} is never seen by camera {n!r}")
    groups = sorted((sorted(c) for c in nx.connected_components(graph)), key=len, reverse=True)
    if len(groups) > 1:
        lonely = groups[-1]
        why = next((p for p in sync.problems() if any(p.startswith(f"{n}:") for n in lonely)), None)
        raise GoatlabInputError(
            f"{paths[lonely[0]]}: camera(s) {', '.join(lonely)} share no synchronised view of the board with "
            f"{', '.join(itertools.chain(*groups[:-1]))}"
            + (f" ({why})" if why else " (carry the board where both groups see it at once)")
        )


def _spanning_init(
    names: list[str], graph: nx.Graph, rel: dict[tuple[str, str], list[tuple[np.ndarray, int]]], views: dict[str, int]
) -> tuple[str, dict[str, np.ndarray]]:
    """The reference camera and every camera's pose in its frame, chained along the maximum spanning tree."""
    ref = max(names, key=lambda n: (views[n], -names.index(n)))
    tree = nx.maximum_spanning_tree(graph, weight="weight")
    poses = {ref: np.eye(4)}
    for a, b in nx.bfs_edges(tree, ref):
        samples = rel[(a, b)] if (a, b) in rel else [(np.linalg.inv(t), w) for t, w in rel[(b, a)]]
        weights = np.array([w for _, w in samples], dtype=np.float64)
        rot = Rotation.from_matrix(np.stack([t[:3, :3] for t, _ in samples])).mean(weights).as_matrix()
        a_t_b = np.eye(4)
        a_t_b[:3, :3] = rot
        a_t_b[:3, 3] = np.median(np.stack([t[:3, 3] for t, _ in samples]), axis=0)
        poses[b] = poses[a] @ a_t_b
    return ref, poses


@dataclasses.dataclass(frozen=True)
class PlaneConstraint:
    """What pairwise ICP measured between two cameras: ``measured`` (4, 4) takes camera ``b``'s
    coordinates to ``a``'s; ``sqrt_info`` (k, 6) weighs the log of the mismatch (rotation vector, then
    translation, on ``b``'s side) in the k directions the planes pin down."""

    a: str
    b: str
    measured: np.ndarray
    sqrt_info: np.ndarray


def _bundle_adjust(
    names: list[str],
    ref: str,
    poses: dict[str, np.ndarray],
    intrinsics: dict[str, Intrinsics],
    boards: list[dict[str, tuple[BoardDetection, np.ndarray]]],
    constraints: Sequence[PlaneConstraint] = (),
) -> tuple[dict[str, np.ndarray], list[np.ndarray], dict[str, float]]:
    """Camera poses (in ``ref``'s frame), board poses and per-camera RMS reprojection (px) after joint
    adjustment of the board corners' reprojection (each weighed by :data:`CORNER_SIGMA_PX`) and of
    the ICP ``constraints``."""
    free = [n for n in names if n != ref]
    cam_index = {n: i for i, n in enumerate(free)}
    obs_cam, obs_board, pts_b, pts_i = [], [], [], []
    x0 = [_vec(poses[n]) for n in free]
    for k, seen in enumerate(boards):
        best = max(seen, key=lambda n: len(seen[n][0].ids))
        x0.append(_vec(poses[best] @ seen[best][1]))
        for n, (det, _) in seen.items():
            obs_cam += [n] * len(det.ids)
            obs_board += [k] * len(det.ids)
            pts_b.append(det.board_points)
            pts_i.append(det.image_points)
    pts_b, pts_i = np.concatenate(pts_b), np.concatenate(pts_i)
    board_ix = np.array(obs_board)
    cam_ix = np.array([cam_index.get(n, -1) for n in obs_cam])
    k_mat = np.stack([intrinsics[n].matrix for n in obs_cam])
    nc = len(free)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        v = x.reshape(-1, 6)
        rc = np.concatenate([Rotation.from_rotvec(v[:nc, :3]).as_matrix(), np.eye(3)[None]]) if nc else np.eye(3)[None]
        tc = np.concatenate([v[:nc, 3:], np.zeros((1, 3))])
        return rc, tc, Rotation.from_rotvec(v[nc:, :3]).as_matrix(), v[nc:, 3:]

    def reprojection(x: np.ndarray) -> np.ndarray:
        rc, tc, rb, tb = unpack(x)
        world = np.einsum("nij,nj->ni", rb[board_ix], pts_b) + tb[board_ix]
        cam = np.einsum("nji,nj->ni", rc[cam_ix], world - tc[cam_ix])  # R_c^T (p - t_c); index -1 = ref
        uv = np.einsum("nij,nj->ni", k_mat, cam)
        return (uv[:, :2] / uv[:, 2:3] - pts_i).ravel()

    def camera(x: np.ndarray, n: str) -> np.ndarray:
        return np.eye(4) if n == ref else _pose(x[6 * cam_index[n] : 6 * cam_index[n] + 6])

    def residuals(x: np.ndarray) -> np.ndarray:
        planes = [
            c.sqrt_info @ _vec(np.linalg.inv(c.measured) @ np.linalg.inv(camera(x, c.a)) @ camera(x, c.b))
            for c in constraints
        ]
        return np.concatenate([reprojection(x) / CORNER_SIGMA_PX, *planes])

    rows_plane = sum(len(c.sqrt_info) for c in constraints)
    sparsity = lil_matrix((2 * len(pts_b) + rows_plane, 6 * (nc + len(boards))), dtype=np.int8)
    rows = np.arange(len(pts_b))
    has = cam_ix >= 0
    for r in (2 * rows, 2 * rows + 1):
        for j in range(6):
            sparsity[r, 6 * (nc + board_ix) + j] = 1
            sparsity[r[has], 6 * cam_ix[has] + j] = 1
    row = 2 * len(pts_b)
    for c in constraints:
        for n in (c.a, c.b):
            if n != ref:
                sparsity[row : row + len(c.sqrt_info), 6 * cam_index[n] : 6 * cam_index[n] + 6] = 1
        row += len(c.sqrt_info)
    fit = least_squares(
        residuals,
        np.concatenate(x0),
        jac_sparsity=sparsity,
        loss="huber",
        f_scale=1.0,
        x_scale="jac",
        method="trf",
        ftol=tol.LSQ_FTOL,
        xtol=tol.LSQ_XTOL,
        max_nfev=100,
    )
    v = fit.x.reshape(-1, 6)
    out = {ref: np.eye(4)} | {n: _pose(v[cam_index[n]]) for n in free}
    err = reprojection(fit.x).reshape(-1, 2)
    rms = {n: float(np.sqrt(np.mean(np.sum(err[np.array(obs_cam) == n] ** 2, axis=1)))) for n in names}
    return out, [_pose(v[nc + k]) for k in range(len(boards))], rms


def static_cloud(background_mm: np.ndarray, intrinsics: Intrinsics) -> o3d.geometry.PointCloud:
    """A camera's static scene as an Open3D cloud in its own frame: 1 cm voxels, normals toward the camera."""
    z = background_mm.astype(np.float64) * 1e-3
    ok = (z > 0) & (z < ICP_DEPTH_MAX_M)
    pts = intrinsics.unproject(z, ok)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(ICP_VOXEL_M)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * ICP_VOXEL_M, max_nn=30))
    cloud.orient_normals_towards_camera_location(np.zeros(3))
    return cloud


def _transformed(cloud: o3d.geometry.PointCloud, pose: np.ndarray) -> o3d.geometry.PointCloud:
    out = o3d.geometry.PointCloud(cloud)
    out.transform(pose)
    return out


def pair_residual(a: o3d.geometry.PointCloud, b: o3d.geometry.PointCloud) -> tuple[float, int]:
    """RMS point-to-plane distance (mm) of ``b``'s points within :data:`RESIDUAL_RADIUS_M` of ``a``'s,
    and their number."""
    pa, na, pb = np.asarray(a.points), np.asarray(a.normals), np.asarray(b.points)
    d, j = cKDTree(pa).query(pb, distance_upper_bound=RESIDUAL_RADIUS_M)
    near = np.isfinite(d)
    if near.sum() == 0:
        return float("nan"), 0
    pp = np.einsum("ij,ij->i", pb[near] - pa[j[near]], na[j[near]])
    return float(1e3 * np.sqrt(np.mean(pp**2))), int(near.sum())


def floor_cloud(cloud: o3d.geometry.PointCloud) -> tuple[o3d.geometry.PointCloud, np.ndarray]:
    """The floor's points of a camera's static scene (its own frame), thinned to :data:`PLANE_VOXEL_M`
    with normals over 10 cm, and the fitted floor's normal (3,)
    (:func:`goatlab.capture.ground.fit_ground_plane`: seeded RANSAC, then least squares); an empty
    cloud when no floor is found.

    The fences and walls are left out: the rails' faces, seen from both sides 3-4 cm apart and a few
    voxels wide, pulled pairwise ICP by 1-4 cm on the simulated corridor.
    """
    pts = np.asarray(cloud.points)
    try:
        ground = fit_ground_plane(pts)
    except NoGroundPlane:
        return o3d.geometry.PointCloud(), np.array([0.0, 0.0, -1.0])
    on_floor = np.flatnonzero(np.abs(ground.height(pts)) < ICP_VOXEL_M)
    floor = cloud.select_by_index(on_floor).voxel_down_sample(PLANE_VOXEL_M)
    floor.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=40))
    floor.orient_normals_towards_camera_location(np.zeros(3))
    return floor, ground.normal


def facing(cloud: o3d.geometry.PointCloud, viewpoint: np.ndarray) -> o3d.geometry.PointCloud:
    """The points of ``cloud`` whose normal faces ``viewpoint`` (3,), in the cloud's frame."""
    p, n = np.asarray(cloud.points), np.asarray(cloud.normals)
    return cloud.select_by_index(np.flatnonzero(np.einsum("ij,ij->i", n, viewpoint - p) > 0))


def point_to_plane_information(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    transformation: np.ndarray,
    radius: float,
    normal: np.ndarray | None = None,
) -> np.ndarray:
    """(6, 6) information matrix of a point-to-plane alignment, per unit point variance: the sum of
    J J^T, J = (p x n, n) over the pairs within ``radius``, in the source's frame (where
    :class:`PlaneConstraint` takes its mismatch: rotation vector, then translation).

    Written here because Open3D's ``get_information_matrix_from_point_clouds`` is point-to-point: it
    credits a plane with constraining the slide along it, which point-to-plane ICP leaves free.
    ``normal`` (3,), the target plane's, replaces the target's point normals: those scatter by
    degrees on a floor, and the scatter would pose as a constraint along it.
    """
    rot = transformation[:3, :3]
    src = np.asarray(source.points)
    d, j = cKDTree(np.asarray(target.points)).query(src @ rot.T + transformation[:3, 3], distance_upper_bound=radius)
    near = np.isfinite(d)
    normals = np.asarray(target.normals)[j[near]] if normal is None else np.tile(normal, (int(near.sum()), 1))
    n = normals @ rot  # R^T n, the target's normals in the source frame
    jac = np.concatenate([np.cross(src[near], n), n], axis=1)
    return jac.T @ jac


def plane_constraints(
    names: list[str], poses: dict[str, np.ndarray], clouds: dict[str, o3d.geometry.PointCloud]
) -> list[PlaneConstraint]:
    """Pairwise point-to-plane ICP (Open3D) between the cameras' large planes, from ``poses``: one
    constraint per pair whose planes overlap (the same surface seen from the same side)."""
    reg = o3d.pipelines.registration
    floors = {n: floor_cloud(c) for n, c in clouds.items()}
    out = []
    for a, b in itertools.combinations(names, 2):
        init = np.linalg.inv(poses[a]) @ poses[b]
        # Only surfaces both cameras see from the same side: a thin fence's two faces are not one surface.
        target, source = facing(floors[a][0], init[:3, 3]), facing(floors[b][0], np.linalg.inv(init)[:3, 3])
        if min(len(target.points), len(source.points)) < PLANE_MIN_POINTS:
            continue
        est = reg.TransformationEstimationPointToPlane()
        result = reg.registration_icp(
            source, target, 2 * PLANE_VOXEL_M, init, est, reg.ICPConvergenceCriteria(max_iteration=30)
        )
        result = reg.registration_icp(
            source, target, PLANE_VOXEL_M, result.transformation, est, reg.ICPConvergenceCriteria(max_iteration=50)
        )
        if result.fitness < ICP_MIN_FITNESS:
            continue
        # ICP slides freely along what the planes leave free (the floor alone: a slide and a turn on
        # it); keep its step only in the directions it pins down better than the board does.
        info = point_to_plane_information(source, target, result.transformation, PLANE_VOXEL_M, floors[a][1])
        info /= POINT_SIGMA_M**2
        strength, directions = np.linalg.eigh(info)
        keep = strength > BOARD_INFO
        pinned = directions[:, keep]
        step = pinned @ (pinned.T @ _vec(np.linalg.inv(init) @ result.transformation))
        if np.linalg.norm(step[:3]) > ICP_MAX_TURN:
            continue
        out.append(PlaneConstraint(a, b, init @ _pose(step), np.sqrt(strength[keep])[:, None] * pinned.T))
    return out


def _world_frame(
    poses: dict[str, np.ndarray], clouds: dict[str, o3d.geometry.PointCloud], board_centres: np.ndarray, source: str
) -> np.ndarray:
    """(4, 4) transform from the reference camera's frame to the world (see the module docstring)."""
    merged = o3d.geometry.PointCloud()
    for n, c in clouds.items():
        merged += _transformed(c, poses[n])
    pts = np.asarray(merged.points)
    up = np.mean([-p[:3, 1] for p in poses.values()], axis=0)
    up /= np.linalg.norm(up)
    try:
        ground = fit_ground_plane(pts, tolerance_m=ICP_VOXEL_M)
    except NoGroundPlane as e:
        raise GoatlabInputError(f"{source}: no floor found in the cameras' static scenes ({e})") from None
    normal = ground.normal if ground.normal @ up > 0 else -ground.normal
    if normal @ up <= np.cos(np.radians(30)):
        raise GoatlabInputError(f"{source}: no floor found: the largest plane does not face the cameras' up direction")
    centre = -ground.offset * ground.normal  # the floor point nearest the reference camera
    flat = board_centres - np.outer((board_centres - centre) @ normal, normal)
    spread = flat - flat.mean(axis=0)
    axis = np.linalg.svd(spread)[2][0] if len(flat) > 1 else np.zeros(3)
    axis -= (axis @ normal) * normal
    if len(flat) < 2 or np.ptp(spread @ axis) < 0.2:
        raise GoatlabInputError(
            f"{source}: the board's path is under 20 cm long: carry it along the corridor "
            "(the direction it travels is +X)"
        )
    axis /= np.linalg.norm(axis)
    if (flat[-1] - flat[0]) @ axis < 0:
        axis = -axis
    rot = np.stack([axis, np.cross(normal, axis), normal])
    origin = flat.mean(axis=0)
    world = np.eye(4)
    world[:3, :3] = rot
    world[:3, 3] = -rot @ origin
    return world


def calibrate(
    paths: Sequence[str | os.PathLike],
    board: BoardSpec = BoardSpec(),
    tolerance_s: float = DEFAULT_TOLERANCE_S,
    icp: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Calibration:
    """Calibrate the cameras of ``paths`` (one board recording per camera; see the module docstring).

    Raises:
        GoatlabInputError: fewer than two recordings, a bad recording, a board never seen or seen by
            no other camera at the same time, cameras that share no view, no floor.
    """
    say = progress or (lambda _: None)
    if len(paths) < 2:
        raise GoatlabInputError(
            f"{paths[0] if paths else 'calibrate'}: give the board recordings of two cameras "
            "or more (one .mkv per camera)"
        )
    names = camera_names(paths)
    where = {n: str(p) for n, p in zip(names, paths)}
    intrinsics, detections, backgrounds, stamps = {}, {}, {}, {}
    for n, p in zip(names, paths):
        with open_recording(p) as rec:
            intrinsics[n] = rec.intrinsics
            stamps[n] = rec.timestamps_s
            detections[n], backgrounds[n] = _read(rec, board)
        say(f"  {n}: {len(stamps[n])} frames, the board in {len(detections[n])}")
    sync = synchronise(stamps, tolerance_s)
    views = {n: len(detections[n]) for n in names}
    boards: list[dict[str, tuple[BoardDetection, np.ndarray]]] = []
    rel: dict[tuple[str, str], list[tuple[np.ndarray, int]]] = {}
    for cap in sync.captures:
        seen = {}
        for n, i in cap.frames.items():
            if i in detections[n] and (pose := board_pose(detections[n][i], intrinsics[n])) is not None:
                seen[n] = (detections[n][i], pose)
        if len(seen) < 2:
            continue
        boards.append(seen)
        for a, b in itertools.combinations(sorted(seen, key=names.index), 2):
            weight = min(len(seen[a][0].ids), len(seen[b][0].ids))
            rel.setdefault((a, b), []).append((seen[a][1] @ np.linalg.inv(seen[b][1]), weight))
    graph = nx.Graph()
    graph.add_nodes_from(names)
    for (a, b), samples in rel.items():
        graph.add_edge(a, b, weight=len(samples))
    _refuse_unconnected(names, graph, views, sync, board, where)
    ref, poses = _spanning_init(names, graph, rel, views)
    poses, board_poses, reprojection = _bundle_adjust(names, ref, poses, intrinsics, boards)
    board_only, board_reprojection = poses, reprojection
    say(
        f"  bundle adjustment over {len(boards)} shared board views: reprojection "
        + ", ".join(f"{n} {reprojection[n]:.2f} px" for n in names)
    )
    clouds = {n: static_cloud(backgrounds[n], intrinsics[n]) for n in names}
    constraints = plane_constraints(names, poses, clouds) if icp else []
    if constraints:
        poses, board_poses, reprojection = _bundle_adjust(names, ref, poses, intrinsics, boards, constraints)
        say(
            f"  with {len(constraints)} point-to-plane ICP constraints: reprojection "
            + ", ".join(f"{n} {reprojection[n]:.2f} px" for n in names)
        )
    moved = {}
    for n in names:
        step = np.linalg.inv(board_only[n]) @ poses[n]
        moved[n] = (_angle_deg(step[:3, :3]), float(1e3 * np.linalg.norm(step[:3, 3])))
    w, h = board.size
    centres = np.array([(p @ [w / 2, h / 2, 0.0, 1.0])[:3] for p in board_poses])
    world = _world_frame(poses, clouds, centres, where[ref])
    world_clouds = {n: _transformed(clouds[n], world @ poses[n]) for n in names}
    residuals = []
    for a, b in itertools.combinations(names, 2):
        rms, count = pair_residual(world_clouds[a], world_clouds[b])
        if count >= 200:
            residuals.append(PairResidual((a, b), rms, count))
    cameras = [Camera(n, intrinsics[n], world @ poses[n]) for n in names]
    shared = {tuple(sorted((a, b), key=names.index)): int(d["weight"]) for a, b, d in graph.edges(data=True)}
    figures = {
        "board": board.to_json(),
        "sync": sync.to_json(),
        "board_views": views,
        "shared_views": [{"cameras": list(k), "views": v} for k, v in shared.items()],
        "reprojection_rms_px": {n: round(reprojection[n], 4) for n in names},
        "reprojection_rms_px_board_only": {n: round(board_reprojection[n], 4) for n in names},
        "icp_constraints": [list(sorted((c.a, c.b), key=names.index)) for c in constraints],
        "icp_residual_mm": [
            {"cameras": list(r.cameras), "rms_mm": round(r.rms_mm, 3), "points": r.points} for r in residuals
        ],
        "icp_moved": {n: {"deg": round(m[0], 4), "mm": round(m[1], 3)} for n, m in moved.items()},
        "recordings": [str(p) for p in paths],
    }
    rig = Rig(cameras, {n: device_serial(p) for n, p in zip(names, paths)}, figures)
    return Calibration(rig, sync, views, shared, reprojection, residuals, moved)
