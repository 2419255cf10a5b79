"""How close the grasps come that the numpy object check drops and MuJoCo's keeps (issue 16).

    .venv/bin/python experiments/bench_grasp_check.py box_03 mug_02 lshape_01 cylinder_04

For each library object: the candidates of ``grasp_sampling.surface_candidates`` (every contact
pair x approach x depth), 2,000 of them drawn (seed 0), checked by ``object_check="boxes"``
(:mod:`mjx_reorient.motion.grasp_clearance`) and by MuJoCo
(:meth:`~mjx_reorient.motion.hand.HandChecker.approach_free`); for those MuJoCo passes and the
boxes check drops, the closest approach of hand and object (``mj_geomDistance``) over the poses
MuJoCo checks. Prints counts per object and the distances' median, p90 and max in mm.
"""

from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

os.environ.setdefault("MJX_REORIENT_CACHE", "off")

from mjx_reorient.motion import grasp_sampling as sampling  # noqa: E402
from mjx_reorient.motion.grasp_config import GraspConfig  # noqa: E402
from mjx_reorient.motion.hand import HandChecker, hand_geometry  # noqa: E402
from mjx_reorient.world import (
    library,  # noqa: E402
)


def candidates(obj, cfg):
    """The contact pairs surface_candidates passes to its object check, and their frames."""
    got = {}
    real = sampling.object_clear

    def spy(o, c, mid, d, n_angles, shifts, width):
        got.update(mid=mid, d=d, n=n_angles, shifts=shifts, width=width)
        return real(o, c, mid, d, n_angles, shifts, width)

    sampling.object_clear = spy
    try:
        sampling.surface_candidates(obj, cfg, hand_geometry().tip_reach)
    finally:
        sampling.object_clear = real
    tip = hand_geometry().tip_reach
    angles = 2 * np.pi * np.arange(got["n"]) / got["n"]
    m = len(got["mid"])
    tcp, *_ = sampling._frames(
        got["mid"], got["d"], np.ones(m), np.zeros((m, 2, 3)), angles, got["shifts"] + tip, tip
    )
    free = real(obj, cfg, got["mid"], got["d"], got["n"], got["shifts"], got["width"])
    opening = np.repeat(got["width"] / 2 + cfg.clearance, got["n"] * len(got["shifts"]))
    return tcp, opening, free.reshape(-1)


def closest(checker: HandChecker, tcp, opening, cfg) -> float:
    """Smallest hand-object distance [m] over the poses approach_free checks."""
    m, d = checker.model, checker.data
    obj = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name == "grasp_object"]
    hand = [
        g
        for g in range(m.ngeom)
        if m.body(m.geom_bodyid[g]).name.startswith("gh_") and m.geom_contype[g]
    ]
    pos, quat = checker._hand_poses(tcp[None])
    wide = max(opening, cfg.approach_opening)
    poses = [(0.0, f) for f in np.linspace(0, 1, 4)]
    poses += [(b, 1.0) for b in np.linspace(0, cfg.pregrasp_distance, cfg.approach_steps)[1:]]
    best = np.inf
    for back, frac in poses:
        q = checker.hand_qpos
        d.qpos[q : q + 3] = pos[0] - back * tcp[:3, 2]
        d.qpos[q + 3 : q + 7] = quat[0]
        d.qpos[checker.finger_qpos] = opening + frac * (wide - opening)
        mujoco.mj_kinematics(m, d)
        for a in hand:
            for b in obj:
                best = min(best, mujoco.mj_geomDistance(m, d, a, b, 0.05, None))
    return best


def main() -> None:
    cfg = GraspConfig()
    dist = []
    for name in sys.argv[1:]:
        obj = library.load_library_object(name)
        tcp, opening, free = candidates(obj, cfg)
        checker = HandChecker(obj, None, cfg.hand_margin, cfg.object_margin)
        rows = np.random.default_rng(0).choice(len(tcp), min(2000, len(tcp)), replace=False)
        mj = checker.approach_free(
            tcp[rows],
            opening[rows],
            cfg.approach_opening,
            cfg.pregrasp_distance,
            cfg.approach_steps,
        )
        lost = rows[mj & ~free[rows]]
        wrong = int(np.sum(free[rows] & ~mj))
        dist += [closest(checker, tcp[r], opening[r], cfg) for r in lost]
        print(
            f"{name}: MuJoCo free {mj.sum()}, boxes drop {len(lost)}, boxes pass touching {wrong}"
        )
    mm = np.asarray(dist) * 1000
    print(
        f"closest approach of the dropped grasps [mm]: median {np.median(mm):.2f}, "
        f"p90 {np.percentile(mm, 90):.2f}, max {mm.max():.2f}, share < 2 mm {(mm < 2).mean():.2f}"
    )


if __name__ == "__main__":
    main()
