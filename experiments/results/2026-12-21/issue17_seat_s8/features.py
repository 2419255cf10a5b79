"""Per grasp of each valid plan: features of the grasp (object frame + at its poses) vs physics outcome."""
import sys, csv, json, numpy as np
from pathlib import Path
sys.path.insert(0, "experiments")
from dataclasses import replace
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.motion.planning import PlannerConfig
from mjx_reorient.motion.sequence import Sequencer
from mjx_reorient.motion.grasp_table import GraspTable
from mjx_reorient.motion import grasp_hold
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.motion.hand import hand_geometry
from mjx_reorient.search.solvers import SolverConfig
from mjx_reorient.geometry import pose_to_matrix

plans_dir, csvf = Path(sys.argv[1]), sys.argv[2]
rows = {r["plan"]: r for r in csv.DictReader(open(csvf))}
hg = hand_geometry()
for name, r in sorted(rows.items()):
    plan, problem = load_plan(plans_dir / f"{name}.plan.json")
    cfg = SolverConfig(budget=10)
    seq_cfg = replace(cfg.sequence, planner=PlannerConfig(planner=cfg.planner, time_limit=cfg.transit_time_limit, seed=cfg.seed))
    sq = Sequencer(problem, seq_cfg)
    gt = GraspTable(sq, seq_cfg.max_grasp_width, GraspTable.default_config(sq, hold_weight=1.0))
    G = gt.grasps; obj = gt.filter.obj
    poses = [plan.start_pose] + [np.asarray(p) for p in plan.reorientation_poses] + [plan.goal_pose]
    hold = grasp_hold.static_hold(obj, gt.config, G.contacts)
    k = 0; q_last = None
    for s in plan.steps:
        if s.kind == "move":
            q_last = np.asarray(s.q)[-1]
        if s.kind != "grasp":
            continue
        T = tcp_pose(sq.scene, q_last[:7])
        To = pose_to_matrix(poses[k])
        rel = np.linalg.inv(To) @ T
        d = np.linalg.norm(np.asarray(G.tcp)[:, :3, :] - rel[None, :3, :], axis=(1, 2))
        g = int(np.argmin(d))
        c = np.asarray(G.contacts[g]); y = np.asarray(G.tcp[g])[:3, 1]
        p1, p2 = c[0:1], c[1:2]
        dd = (p2 - p1) / np.linalg.norm(p2 - p1)
        n1, n2, ok = grasp_hold._contact_normals(obj.mesh, p1, p2, dd)
        frac = grasp_hold._patch_fraction(obj.mesh, c, np.concatenate([n1, n2]), hg.pad_half_width, 0.001, 7)
        feats = []
        for pose in (poses[k], poses[k + 1]):
            R = pose_to_matrix(pose)[:3, :3]
            nz = (R @ np.concatenate([n1, n2]).T)[2]  # outward normals' world z
            com_w = R @ np.asarray(obj.com)
            mid = R @ c.mean(0)
            yw = R @ y
            nn = R @ np.concatenate([n1, n2]).T
            feats.append((nz.max(), abs(yw[2]), (nn[2,0]+nn[2,1])/2))
        arms = grasp_hold.torque_arms(obj, np.asarray(G.tcp[g:g+1]), np.asarray(G.contacts[g:g+1]))
        grav = grasp_hold.carry_gravity(np.array([poses[k][3:7], poses[k+1][3:7]]))
        lev = np.abs(arms @ grav.T)[0]
        tq = lev.max() * obj.mass * 9.81
        arm = np.linalg.norm(np.cross(y, np.asarray(obj.com) - c.mean(0)))
        print(f"{name:16s} {r['success']:5s} {r['first']:15s} g{k} match {d[g]*1e3:5.1f} w {G.width[g]*1e3:5.1f} q {G.quality[g]:.3f} hold {hold[g]:.2f} patch {frac[0]:.2f}/{frac[1]:.2f} "
              f"arm {arm*1e3:5.1f} mm m {obj.mass:.3f} lev {lev[0]*1e3:4.1f}/{lev[1]*1e3:4.1f}/{lev[2]*1e3:4.1f} T {tq*1e3:5.1f} mNm | pick nz {feats[0][0]:+.2f} yz {feats[0][1]:.2f} wedge {feats[0][2]:+.2f} | place nz {feats[1][0]:+.2f} yz {feats[1][1]:.2f} wedge {feats[1][2]:+.2f}", flush=True)
        k += 1
