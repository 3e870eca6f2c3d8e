"""Speed and realism of synthetic capture: the goat in the corridor seen by the eight depth cameras.

Prints seconds per view for ray casting and for the sensor simulation (median of repeats), what the
simulated frames hold (goat pixels, invalid pixels), and the simulated sensor's figures next to the real
Azure Kinect's (shared/spec/sensor_stats.md), measured the same way. Run:
    .venv/bin/python benchmarks/bench_capture.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import trimesh

from goatlab.capture import edge_crossings, patch_noise
from goatlab.capture.sim import (
    FENCE_ID, GOAT_ID, Raycaster, Scene, corridor_cameras, corridor_scene, fov_mask, goat_mask, simulate_depth,
)  # fmt: skip
from goatlab.capture.sim.validation import (
    AZURE_EDGES, AZURE_LAG1, AZURE_NOISE, box_and_wall_scene, plane_noise, plane_scene,
)  # fmt: skip
from goatlab.model import GoatModel

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_line, median_time, run_with_options  # noqa: E402


def main(repeats: int = 3, seed: int = 0) -> None:
    print(machine_line())
    gm = GoatModel.load()
    goat = trimesh.Trimesh(gm().vertices[0].detach().numpy().astype(np.float64), gm.faces.numpy(), process=False)
    scene = corridor_scene(goat)
    t = time.perf_counter()
    raycaster = Raycaster(scene)
    cameras = corridor_cameras()
    views = [raycaster.render(c) for c in cameras]  # the first call builds Embree's BVH
    print(f"scene: {sum(len(o.mesh.faces) for o in scene.objects)} triangles; set-up and first pass "
          f"{time.perf_counter() - t:.2f} s for {len(cameras)} views")  # fmt: skip
    rng = np.random.default_rng(seed)
    fov = fov_mask(*cameras[0].intrinsics.shape)
    print("\nview          render s   sensor s   goat px   goat valid   fence-hidden   invalid in FOV")
    render_s, sensor_s = [], []
    alone = Raycaster(Scene([scene.objects[0]]))  # the goat without the corridor
    for cam, view in zip(cameras, views):
        render_s.append(median_time(lambda c=cam: raycaster.render(c), repeats)[0])
        seconds, depth = median_time(lambda v=view: simulate_depth(v, rng), repeats)
        sensor_s.append(seconds)
        goat_px = goat_mask(view)
        solo = alone.render(cam).object_id == GOAT_ID
        hidden = (solo & (view.object_id == FENCE_ID)).sum() / solo.sum()
        print(f"{cam.name:12s} {render_s[-1]:9.3f} {sensor_s[-1]:10.3f} {goat_px.sum():9d} "
              f"{(depth[goat_px] > 0).mean():12.1%} {hidden:14.1%} {(depth[fov] == 0).mean():16.1%}")  # fmt: skip
    print(f"mean         {np.mean(render_s):9.3f} {np.mean(sensor_s):10.3f}   (seconds per 640x576 view)")

    print("\nplane noise (median std of 7x7 plane-fit residuals, mm)")
    print("range m  incidence   simulated   real    lag-1   frontal sim")
    walls = Raycaster(plane_scene())
    for distance, incidence, real in AZURE_NOISE:
        sim = plane_noise(walls, distance, incidence, np.random.default_rng(seed))
        frontal = plane_noise(walls, distance, 0.0, np.random.default_rng(seed))
        print(f"{distance:7.1f} {incidence:8.0f}deg {sim.std_mm:10.2f} {real:7.2f} {sim.lag1:8.2f} "
              f"{frontal.std_mm:11.2f}")  # fmt: skip
    print(f"real lag-1: {AZURE_LAG1[0]}-{AZURE_LAG1[1]}")

    edge_scene, edge_camera = box_and_wall_scene()
    edge_view = Raycaster(edge_scene).render(edge_camera)
    stats = edge_crossings(simulate_depth(edge_view, np.random.default_rng(seed)))
    print(f"\ndepth edges (box 1.2 m before a wall at 2.0 m, {stats.crossings} crossings)"
          "   simulated   real")  # fmt: skip
    rows = [
        ("crossings with flying pixels", stats.flying_fraction, AZURE_EDGES["flying_fraction"], "%"),
        ("flying px per flying crossing", np.mean(stats.flying[stats.flying > 0]), AZURE_EDGES["flying_px"], ""),
        ("flying px at 1 px", np.mean(stats.flying_offsets == 1), AZURE_EDGES["flying_at_1px"], "%"),
        ("band invalid", stats.band_invalid_fraction, AZURE_EDGES["band_invalid"], "%"),
        ("band flying", stats.band_flying_fraction, AZURE_EDGES["band_flying"], "%"),
        ("gap 0 px", np.mean(stats.gaps == 0), AZURE_EDGES["gap_0px"], "%"),
        ("gap median px", np.median(stats.gaps), AZURE_EDGES["gap_median_px"], ""),
        ("gap p90 px", np.percentile(stats.gaps, 90), AZURE_EDGES["gap_p90_px"], ""),
    ]
    for name, sim, real, unit in rows:
        fmt = (lambda x: f"{x:9.1%}") if unit == "%" else (lambda x: f"{x:9.2f}")
        print(f"  {name:58s}{fmt(sim)} {fmt(real)}")
    frontal = simulate_depth(walls.render(edge_camera), np.random.default_rng(seed))
    noise = patch_noise(frontal, edge_camera.intrinsics).std_mm
    print(f"\nfrontal white wall at 2 m: invalid in FOV {(frontal[fov] == 0).mean():.2%} (real walls 0.1-0.5%; "
          f"the model's floor is 1%), patch noise {noise:.2f} mm")  # fmt: skip


if __name__ == "__main__":
    run_with_options(main, __doc__, repeats=3, seed=0)
