import sys, csv, re, numpy as np, trimesh
from scipy.spatial import cKDTree
from pathlib import Path
from dataclasses import replace
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.geometry import pose_to_matrix
RAD = float(sys.argv[3]) if len(sys.argv) > 3 else 0.010
def seat(pts, c, d):
    tree = cKDTree(pts); out = []
    for k, out_dir in ((0, -d), (1, d)):
        idx = tree.query_ball_point(c[k], RAD)
        q = pts[idx] - c[k]
        h = q @ out_dir
        j = int(np.argmax(h)); t = pts[idx][j]
        out.append((h[j], t))
    v = out[0][1] - out[1][1]; v = v - (v @ d) * d
    return out[0][0], out[1][0], np.linalg.norm(v)
plans_dir, csvf = Path(sys.argv[1]), sys.argv[2]
rows = {r["plan"]: r for r in csv.DictReader(open(csvf))}
for name, r in sorted(rows.items()):
    plan, problem = load_plan(plans_dir / f"{name}.plan.json")
    cfg = SolverConfig(budget=10)
    seq_cfg = replace(cfg.sequence, planner=PlannerConfig(planner=cfg.planner, time_limit=cfg.transit_time_limit, seed=cfg.seed))
    sq = Sequencer(problem, seq_cfg); gt = GraspTable(sq, seq_cfg.max_grasp_width)
    G = gt.grasps; obj = gt.filter.obj
    pts = np.concatenate([trimesh.sample.sample_surface_even(h, max(200, int(h.area / 1e-6 * 2)), seed=1)[0] for h in obj.hulls] + [np.concatenate([h.vertices for h in obj.hulls])])
    poses = [plan.start_pose] + [np.asarray(p) for p in plan.reorientation_poses] + [plan.goal_pose]
    k = 0; q_last = None
    for s in plan.steps:
        if s.kind == "move": q_last = np.asarray(s.q)[-1]
        if s.kind != "grasp": continue
        rel = np.linalg.inv(pose_to_matrix(poses[k])) @ tcp_pose(sq.scene, q_last[:7])
        g = int(np.argmin(np.linalg.norm(np.asarray(G.tcp)[:, :3, :] - rel[None, :3, :], axis=(1, 2))))
        c = np.asarray(G.contacts[g]); d = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
        e1, e2, off = seat(pts, c, d)
        hm = trimesh.util.concatenate(list(obj.hulls))
        def nrm(mesh):
            o = np.array([c[0] - 0.02 * d, c[1] + 0.02 * d]); dirs = np.array([d, -d])
            f = mesh.ray.intersects_first(o, dirs)
            return np.asarray(mesh.face_normals)[f]
        out = []
        for mesh in (obj.mesh, hm):
            n = nrm(mesh); b = n[1] - n[0]; b /= np.linalg.norm(b)
            a1 = np.degrees(np.arccos(np.clip(-n[0] @ d, -1, 1))); a2 = np.degrees(np.arccos(np.clip(n[1] @ d, -1, 1)))
            out.append((np.degrees(np.arccos(np.clip(b @ d, -1, 1))), a1, a2))
        extra = " | mesh tilt %4.1f a %4.1f %4.1f | hull tilt %4.1f a %4.1f %4.1f" % (*out[0], *out[1])
        print(f"{name:16s} {r['success']:5s} slip {float(r['max_slip_mm']):5.2f} g{k} e {e1*1e3:+4.1f} {e2*1e3:+4.1f} off {off*1e3:5.1f} torq {max(e1,e2)*off*1e6:6.1f}" + extra, flush=True)
        k += 1
