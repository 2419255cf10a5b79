import sys, copy, glob
sys.path.insert(0, sys.argv[1])
import numpy as np, mujoco
from mjx_reorient.motion.plan import load_plan, pose_error
from mjx_reorient.world.scene import Scene
from mjx_reorient.world import robot
for f in sorted(glob.glob(sys.argv[2] + "/*.plan.json")):
    plan, problem = load_plan(f)
    sc = Scene(problem); m = copy.copy(sc.model); d = mujoco.MjData(m)
    out = []
    poses = [("start", problem.start_pose), *[("mid", p) for p in (plan.reorientation_poses if plan.status == "solved" else [])], ("goal", problem.goal_pose)]
    for label, pose in poses:
        d.qpos[:] = m.qpos0; d.qvel[:] = 0
        d.qpos[sc.arm_qpos] = robot.HOME_Q; d.qpos[sc.finger_qpos] = robot.FINGER_MAX
        d.qpos[sc.object_qpos:sc.object_qpos+7] = pose
        d.ctrl[:7] = robot.HOME_Q; d.ctrl[7] = robot.FINGER_MAX
        mujoco.mj_forward(m, d)
        for _ in range(1000): mujoco.mj_step(m, d)
        p = d.qpos[sc.object_qpos:sc.object_qpos+7].copy(); p[3:] /= np.linalg.norm(p[3:])
        dp, dr = pose_error(p, pose)
        out.append(f"{label} {dp*1000:.1f}mm/{np.degrees(dr):.1f}deg")
    print(f.split("/")[-1].split(".")[0], plan.status, " ".join(out), flush=True)
