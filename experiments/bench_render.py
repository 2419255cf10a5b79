"""Offscreen rendering speed of plan videos: seconds per frame with and without shadows.

Renders ``--frames`` frames of a plan's kinematic replay (``viz.render.replay`` through a
``PlanRecorder`` without a video file, so encoding is left out) at the given size, with
``video_shadows`` off (the default) and on, ``--repeats`` times each, and prints the medians.

    MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa .venv/bin/python experiments/bench_render.py PLAN.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from mjx_reorient.motion.plan import load_plan_scene  # noqa: E402
from mjx_reorient.viz.render import PlanRecorder, RenderConfig  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--size", default="640x480")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    plan, problem, scene = load_plan_scene(args.plan)
    d = scene.data
    for shadows in (False, True):
        cfg = RenderConfig(width=w, height=h, video_shadows=shadows)
        rec = PlanRecorder(scene, problem.goal_pose, strip="/dev/null.png", config=cfg)
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            for _ in range(args.frames):
                rec.render(d, shadows)
            times.append((time.perf_counter() - t) / args.frames)
        rec.renderer.close()
        print(
            f"{w}x{h} shadows={'on' if shadows else 'off'}: median {statistics.median(times):.3f} s "
            f"per frame over {args.repeats} x {args.frames} frames ({', '.join(f'{x:.3f}' for x in times)})",
            flush=True,
        )


if __name__ == "__main__":
    main()
