"""Run a plan in physics; after each grasp step and 0.3 s into the following carry, dump pad-object contacts in the tcp frame."""
import sys, numpy as np, mujoco
from mjx_reorient.motion import execution
from mjx_reorient.motion.plan import load_plan
sys.path.insert(0, "experiments"); from i17_physics import config_from
plan, problem = load_plan(sys.argv[1]); cfg = config_from(sys.argv[2:])
f6 = np.zeros(6)
def dump(run, tag):
    d, m = run.data, run.model; n = d.ncon
    R = d.site_xmat[run.tcp].reshape(3, 3); p = d.site_xpos[run.tcp]
    g = d.contact.geom[:n]
    for k, pads in enumerate(run.pad_sets):
        h = np.nonzero((np.isin(g[:, 0], pads) & run.is_object[g[:, 1]]) | (np.isin(g[:, 1], pads) & run.is_object[g[:, 0]]))[0]
        s = []
        for i in h:
            mujoco.mj_contactForce(m, d, int(i), f6)
            c = R.T @ (d.contact.pos[i] - p); nn = R.T @ d.contact.frame[i][:3]
            s.append(f"({c[0]*1e3:+5.1f},{c[1]*1e3:+5.1f},{c[2]*1e3:+5.1f}) n=({nn[0]:+.2f},{nn[1]:+.2f},{nn[2]:+.2f}) {f6[0]:5.1f}N")
        print(f"   {tag} pad{k}: {len(h)} contacts " + " ".join(s))
    rel = run.object_in_tcp()
    print(f"   {tag} obj in tcp {np.round(rel*1e3,2)}")
odo = execution._do_step
def do(run, i, s, unc, down):
    odo(run, i, s, unc, down)
    if s.kind == "grasp":
        print(f"step {i} grasp t={run.data.time:.2f}"); dump(run, "closed")
    if s.kind == "move" and s.holding:
        print(f"step {i} carry end t={run.data.time:.2f}"); dump(run, "carried")
execution._do_step = do
res = execution.execute_plan(plan, problem, cfg)
print(res.success, res.reason)
