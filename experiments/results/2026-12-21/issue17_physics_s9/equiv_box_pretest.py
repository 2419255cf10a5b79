# lift_is_clear with and without the box pre-test, on every plan's first lift of a folder
import sys, numpy as np
from pathlib import Path
from mjx_reorient.motion import held_clearance as H
from mjx_reorient.motion.plan import load_plan
from mjx_reorient.motion.collision import CollisionChecker
from mjx_reorient.geometry import invert, pose_to_matrix
from mjx_reorient.motion.ik import tcp_pose
from mjx_reorient.world.scene import Scene
n = same = far = 0
for f in sorted(Path(sys.argv[1]).glob('*.plan.json')):
    plan, problem = load_plan(f)
    if plan.status != 'solved': continue
    scene = Scene(problem); ck = CollisionChecker(scene)
    i = next(k for k, s in enumerate(plan.steps) if s.kind == 'move' and s.holding)
    q = plan.steps[i].q
    t_rel = invert(tcp_pose(scene, q[0])) @ pose_to_matrix(problem.start_pose)
    ck.set_attached(t_rel, plan.steps[i-1].width, allow_table_contact=True)
    z = np.array([tcp_pose(scene, x)[2, 3] for x in q]); m = 1 + int(np.argmax(z - z[0] > 0.075))
    lift = q[:m]
    for c in (0.003, 0.02):
        a = H.lift_is_clear(ck, lift, c)
        f0 = H._far(ck, lift[0], lift[-1], c)
        orig = H._far; H._far = lambda *x: False
        b = H.lift_is_clear(ck, lift, c); H._far = orig
        n += 1; same += a == b; far += f0
print(f"{n} lifts x clearances: same verdict {same}, box pre-test answered {far}")
