"""Camera benchmark (issue 14; §5.2's images): frames per second of 320 x 240 JPEG pictures on one core.

Both camera kinds are timed on the default museum with 20 visitors: the on-board camera from the
approach pose of every exhibit (the head panned a little each time) and every scene camera, each
frame rendered by numba column casting (sim/camera_kernels.py) and encoded as JPEG by Pillow, i.e.
what the simulator does for one `hw.camera.request`. The baseline, in the same run, is the slow numpy
twin of the renderer (sim/camera_reference.py) on the same views, plus the same JPEG encoding. The
check against truth: the fast images agree with the reference images pixel by pixel. JIT compilation
is warmed up first; each figure is the median of repeated timed runs.
Last line of stdout: one JSON object; `camera_fps` is the slower of the two camera kinds. Other benchmarks
(bench/web.py) import `measure_camera_fps()` from here.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from shared.museum import load_default_museum  # noqa: E402
from sim import camera_kernels as ck  # noqa: E402
from sim.camera_reference import column_hits_ref, shade_columns_ref  # noqa: E402
from sim.cameras import MAX_HITS, PARAMS, Cameras, View, jpeg, onboard_view, scene_view  # noqa: E402
from sim.world import World  # noqa: E402

WIDTH, HEIGHT = 320, 240
VISITORS = 20
SEED = 1997
REPEATS = 5


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _setup() -> tuple[Cameras, list[View], list[View], np.ndarray]:
    museum = load_default_museum()
    world = World(museum, seed=SEED, visitors=VISITORS)
    for _ in range(50):
        world.step()
    cams = Cameras(world, WIDTH, HEIGHT)
    rng = np.random.default_rng(SEED)
    onboard = [onboard_view(e.approach, float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-0.2, 0.1)))
               for e in museum.exhibits]
    scene = [scene_view(museum, c.id) for c in museum.cameras]
    return cams, onboard, scene, cams.circles(with_robot=True)


def _fps(render, views: list[View], frames: int, repeats: int) -> float:
    """Median over repeated runs of frames per second, cycling through the views."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(frames):
            jpeg(render(views[k % len(views)]))
        rates.append(frames / (time.perf_counter() - t0))
    return statistics.median(rates)


def _reference(cams: Cameras, circles: np.ndarray):
    r = cams.renderer
    sc = r.scene

    def render(view: View) -> np.ndarray:
        f, offsets = r._columns(view.fov)
        hits = column_hits_ref(view.x, view.y, view.yaw, offsets, sc.segs, sc.kinds, circles, MAX_HITS)
        return shade_columns_ref(r.height, r.width, *hits, view.x, view.y, view.z, view.yaw, view.tilt, f, offsets,
                                 sc.segs, sc.mat, circles, sc.textures, PARAMS)

    return render


def run(frames: int = 40, repeats: int = REPEATS, baseline: bool = True) -> dict:
    """Every figure of the benchmark as a dict (camera_fps first)."""
    cams, onboard, scene, circles = _setup()
    fast = lambda v: cams.renderer.render(v, cams.circles(with_robot=v.camera != "onboard"))  # noqa: E731
    fast(onboard[0])                                       # JIT warm-up (cached compilation loads here)
    out: dict = {}
    on_fps = _fps(fast, onboard, frames, repeats)
    sc_fps = _fps(fast, scene, frames, repeats)
    out["camera_fps"] = round(min(on_fps, sc_fps), 1)
    out["camera_fps_onboard"] = round(on_fps, 1)
    out["camera_fps_scene"] = round(sc_fps, 1)
    t0 = time.perf_counter()
    for k in range(frames):
        cams.renderer.render(onboard[k % len(onboard)], circles)
    out["render_only_fps"] = round(frames / (time.perf_counter() - t0), 1)
    out["jpeg_kb"] = round(statistics.median(len(jpeg(fast(v))) for v in onboard + scene) / 1024, 1)
    if baseline:
        ref = _reference(cams, circles)
        views = onboard[:3] + scene
        out["baseline_numpy_fps"] = round(_fps(ref, views, len(views), max(1, repeats // 2)), 2)
        agree = [float((np.abs(ref(v).astype(int) - cams.renderer.render(v, circles).astype(int)).max(axis=2) <= 1)
                       .mean()) for v in views]
        out["reference_agreement"] = round(min(agree), 5)
        out["speedup"] = round(min(on_fps, sc_fps) / out["baseline_numpy_fps"], 1)
    return out


def measure_camera_fps(frames: int = 40, repeats: int = REPEATS) -> float:
    """Frames per second of 320 x 240 JPEG camera pictures on one core (the slower camera kind)."""
    return run(frames, repeats, baseline=False)["camera_fps"]


def main() -> None:
    log(f"cameras: {WIDTH} x {HEIGHT} JPEG, default museum, {VISITORS} visitors, medians of {REPEATS} runs; "
        f"kernel {ck.__name__}")
    res = run()
    for k, v in res.items():
        log(f"  {k}: {v}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
