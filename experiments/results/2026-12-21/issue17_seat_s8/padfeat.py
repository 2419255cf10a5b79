"""Pad-vs-hull contact features of the grasps of each plan (reconstructed as features.py)."""
import sys, csv, numpy as np, trimesh
from pathlib import Path
from dataclasses import replace
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.motion.hand import hand_geometry
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.geometry import pose_to_matrix

hg = hand_geometry()
Z0, Z1, HX = hg.tip_reach - hg.pad_length, hg.tip_reach, hg.pad_half_width
TOL = float(sys.argv[3]) if len(sys.argv) > 3 else 0.0005

def pad_stats(pts, tcp, c, width):
    P = (np.linalg.inv(tcp) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
    foot = (np.abs(P[:, 0]) <= HX) & (P[:, 2] >= Z0) & (P[:, 2] <= Z1)
    out = []
    for side in (-1, 1):  # pad at -y moves +y (contact 0); pad at +y moves -y (contact 1)
        s = side * P[:, 1]  # distance outward along the pad's side
        cy = side * (np.linalg.inv(tcp) @ np.r_[c[0 if side < 0 else 1], 1])[1]
        band = foot & (s <= cy + 0.01) & (s >= cy - 0.01)
        if not band.any():
            out.append((np.nan, 0, 0, np.zeros(2))); continue
        s0 = s[band].max()
        touch = band & (s >= s0 - TOL)
        xz = P[touch][:, [0, 2]]
        span = np.ptp(xz, axis=0)
        out.append((s0 - cy, span[0], span[1], xz.mean(0)))
    off = np.linalg.norm(out[0][3] - out[1][3])
    return out, off

plans_dir, csvf = Path(sys.argv[1]), sys.argv[2]
rows = {r["plan"]: r for r in csv.DictReader(open(csvf))}
for name, r in sorted(rows.items()):
    plan, problem = load_plan(plans_dir / f"{name}.plan.json")
    cfg = SolverConfig(budget=10)
    seq_cfg = replace(cfg.sequence, planner=PlannerConfig(planner=cfg.planner, time_limit=cfg.transit_time_limit, seed=cfg.seed))
    sq = Sequencer(problem, seq_cfg)
    gt = GraspTable(sq, seq_cfg.max_grasp_width)
    G = gt.grasps; obj = gt.filter.obj
    pts = np.concatenate([trimesh.sample.sample_surface_even(h, max(200, int(h.area / 1e-6 * 4)), seed=1)[0] for h in obj.hulls] + [obj.hull_vertices if hasattr(obj,'hull_vertices') else np.concatenate([h.vertices for h in obj.hulls])])
    poses = [plan.start_pose] + [np.asarray(p) for p in plan.reorientation_poses] + [plan.goal_pose]
    k = 0; q_last = None
    for s in plan.steps:
        if s.kind == "move":
            q_last = np.asarray(s.q)[-1]
        if s.kind != "grasp":
            continue
        rel = np.linalg.inv(pose_to_matrix(poses[k])) @ tcp_pose(sq.scene, q_last[:7])
        d = np.linalg.norm(np.asarray(G.tcp)[:, :3, :] - rel[None, :3, :], axis=(1, 2))
        g = int(np.argmin(d))
        st, off = pad_stats(pts, np.asarray(G.tcp[g]), np.asarray(G.contacts[g]), G.width[g])
        txt = " | ".join(f"e {a*1e3:+5.1f} sx {b*1e3:4.1f} sz {cc*1e3:4.1f}" for a, b, cc, _ in st)
        print(f"{name:16s} {r['success']:5s} {r['first']:14s} g{k} n{len(pts)} {txt} | off {off*1e3:5.1f} mm", flush=True)
        k += 1
