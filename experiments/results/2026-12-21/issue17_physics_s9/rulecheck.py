# usage: PYTHONPATH=<tree> python rulecheck.py PLAN.plan.json ...  (output: rulecheck_near_clutter.txt)
# for plans: does each held move's lift / set-down keep the held-clearance rule (3 mm)? and how far does it run sideways
import sys, numpy as np
from pathlib import Path
sys.path.insert(0, '/work/main/experiments')
from s9_physics_diag import _planned_objects
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.motion.held_clearance import lift_is_clear
from mjx_reorient.geometry import invert, pose_to_matrix
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.world.scene import Scene
for f in sys.argv[1:]:
    plan, problem = load_plan(f); scene = Scene(problem); ck = CollisionChecker(scene)
    infos = _planned_objects(plan, problem, scene); out = []
    for i, info in enumerate(infos):
        if info is None: continue
        q = plan.steps[i].q; grasp_w = plan.steps[i-1].width
        t_rel = invert(tcp_pose(scene, q[0])) @ pose_to_matrix(info['pick'])
        ck.set_attached(t_rel, grasp_w, allow_table_contact=True)
        t = np.array([tcp_pose(scene, x)[:3, 3] for x in q])
        n = 1 + int(np.argmax(t[:, 2] - t[0, 2] > 0.075)); m = len(q) - 1 - int(np.argmax(t[::-1, 2] - t[-1, 2] > 0.075))
        lift, down = q[:n], q[m:][::-1]
        out.append((lift_is_clear(ck, lift, 0.003), round(1000*np.linalg.norm(t[n-1,:2]-t[0,:2]),1), lift_is_clear(ck, down, 0.003), round(1000*np.linalg.norm(t[m,:2]-t[-1,:2]),1)))
    print(Path(f).name.split('.')[0], 'per held move (lift ok, lift sideways mm, set-down ok, set-down sideways mm):', out)
