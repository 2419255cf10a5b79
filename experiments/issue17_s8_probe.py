"""Issue 17 items 1-4, session 8: are the dev ``no_chain`` problems impossible for the Panda hand,
or only for our grasp set and resting orientations?

    nice -n 10 .venv/bin/python experiments/issue17_s8_probe.py P.json [P.json ...]

Per problem and setting, the table graph of ``issue17_unsolved.py`` (every resting orientation of
the hull plus the start's and the goal's own; per orientation the grasps free of the table, an
upper bound over yaw and x-y) and its shortest chain. Settings: ``default``; ``dense`` (4x the
surface samples, 6 rays, 36 approaches, 8 finger depths); ``wide`` (dense, approaches from any
direction, tcp at the table, quality threshold 0.3); ``wide+rolls`` (wide, and orientations
between: every base rotated about the horizontal in 10 deg steps up to 90 deg, not only hull
faces: an upper bound for rolling objects, where such tilts may rest). ``--rest``: only the
orientations the object alone stays at when released there in MuJoCo.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from issue17_unsolved import _all_bases, _setup, shortest  # noqa: E402

DENSE = dict(
    n_surface_samples=4000,
    n_rays=6,
    n_approach=36,
    finger_depths=(0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.028, 0.035),
)
LOOSE = dict(max_approach_up=1.0, min_tcp_height=0.0, alpha=0.3)
WIDE = dict(DENSE, **LOOSE)


def _rolls(rots):
    out = []
    for r in rots:
        for ax in (
            [1, 0, 0],
            [0, 1, 0],
            [np.sqrt(0.5), np.sqrt(0.5), 0],
            [np.sqrt(0.5), -np.sqrt(0.5), 0],
        ):
            for deg in range(10, 91, 10):
                out.append(Rotation.from_rotvec(np.deg2rad(deg) * np.asarray(ax)).as_matrix() @ r)
    return np.asarray(out)


def probe(path: Path, name: str, overrides: dict, rolls: bool, rest: bool = False) -> str:
    from mjx_reorient.search.candidates import _table_masks
    from mjx_reorient.world.placements import resting_height

    t0 = time.perf_counter()
    p, sq, table = _setup(path, overrides)
    s_m = table.mask("start", p.start_pose)
    g_m = table.mask("goal", p.goal_pose)
    rots, heights = _all_bases(p)
    if rolls:
        extra = _rolls(rots)
        rots = np.concatenate([rots, extra])
        heights = np.concatenate(
            [heights, [resting_height(p.obj, r, p.table.height) for r in extra]]
        )
    if rest:  # only the orientations the object alone stays at in MuJoCo (motion/at_rest.py)
        from mjx_reorient.geometry import matrix_to_pose
        from mjx_reorient.motion.at_rest import settle

        keep = []
        for i, (r, h) in enumerate(zip(rots, heights, strict=True)):
            t4 = np.eye(4)
            t4[:3, :3], t4[:3, 3] = r, [0.5, 0.0, h]
            keep.append(i < 2 or settle(p.obj, matrix_to_pose(t4), p.table.height).at_rest())
        rots, heights = rots[np.asarray(keep)], heights[np.asarray(keep)]
    t = _table_masks(table, rots, heights)
    d, chains = shortest(s_m, g_m, t)
    return (
        f"{path.stem} {name} grasps={len(table.grasps.width)} S={int(s_m.sum())} "
        f"G={int(g_m.sum())} bases={len(rots)} S_bases={int((t & s_m).any(1).sum())} "
        f"G_bases={int((t & g_m).any(1).sum())} min_intermediate={'none' if d is None else d} "
        f"chains={chains[:3]} ({time.perf_counter() - t0:.1f} s)"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", type=Path, nargs="+")
    ap.add_argument("--settings", default="default,dense,wide,wide+rolls")
    ap.add_argument("--rest", action="store_true", help="only bases the object stays at")
    args = ap.parse_args(argv)
    table = {
        "default": ({}, False),
        "dense": (DENSE, False),
        "wide": (WIDE, False),
        "wide+rolls": (WIDE, True),
        "default+rolls": ({}, True),
        "up": (dict(max_approach_up=1.0), False),
        "lowtcp": (dict(min_tcp_height=0.0), False),
        "alpha": (dict(alpha=0.3), False),
        "loose": (dict(max_approach_up=1.0, min_tcp_height=0.0, alpha=0.3), False),
        "m_appr": (dict(LOOSE, n_approach=36), False),
        "m_samp": (dict(LOOSE, n_surface_samples=4000), False),
        "m_depth": (dict(LOOSE, finger_depths=DENSE["finger_depths"]), False),
        "m_rays": (dict(LOOSE, n_rays=6), False),
        "m_as": (dict(LOOSE, n_approach=24, n_surface_samples=2000), False),
        "depth": (dict(finger_depths=DENSE["finger_depths"]), False),
        "d3": (dict(finger_depths=(0.003, 0.005, 0.010, 0.020, 0.035)), False),
        "d28": (dict(finger_depths=(0.005, 0.010, 0.020, 0.028, 0.035)), False),
        "d_alpha": (dict(finger_depths=DENSE["finger_depths"], alpha=0.3), False),
        "d_up": (dict(finger_depths=DENSE["finger_depths"], max_approach_up=1.0), False),
        "d_low": (dict(finger_depths=DENSE["finger_depths"], min_tcp_height=0.0), False),
        "loose+rolls": (dict(max_approach_up=1.0, min_tcp_height=0.0, alpha=0.3), True),
    }
    for f in args.problems:
        for s in args.settings.split(","):
            print(probe(f, s, *table[s], rest=args.rest), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
