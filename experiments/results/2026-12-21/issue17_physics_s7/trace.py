"""Trace a plan in physics: per step, the object-table force/depth peaks, pad forces, slip."""
import sys, numpy as np, mujoco
from mjx_reorient.motion import execution
from mjx_reorient.motion.plan import load_plan
sys.path.insert(0, "experiments"); from i17_physics import config_from
plan, problem = load_plan(sys.argv[1]); cfg = config_from(sys.argv[2:])
st = {"f": 0.0, "ft": 0, "d": 0.0, "pad": [0.0, 0.0]}
f6 = np.zeros(6); orig = execution._Runner.step
def step(self):
    orig(self); d = self.data; n = d.ncon
    if not n: return
    g = d.contact.geom[:n]; tab = self.scene.table_geom
    hit = ((g[:, 0] == tab) & self.is_object[g[:, 1]]) | ((g[:, 1] == tab) & self.is_object[g[:, 0]])
    f = 0.0
    for i in np.nonzero(hit)[0]:
        mujoco.mj_contactForce(self.model, d, int(i), f6); f += f6[0]
    if f > st["f"]: st["f"], st["ft"] = f, d.time
    if hit.any(): st["d"] = max(st["d"], -d.contact.dist[:n][hit].min())
    for k, pads in enumerate(self.pad_sets):
        h = (np.isin(g[:, 0], pads) & self.is_object[g[:, 1]]) | (np.isin(g[:, 1], pads) & self.is_object[g[:, 0]])
        fp = 0.0
        for i in np.nonzero(h)[0]:
            mujoco.mj_contactForce(self.model, d, int(i), f6); fp += f6[0]
        st["pad"][k] = max(st["pad"][k], fp)
execution._Runner.step = step
odo = execution._do_step
def do(run, i, s, unc, down):
    st.update(f=0.0, ft=0, d=0.0, pad=[0.0, 0.0]); t0 = run.data.time
    odo(run, i, s, unc, down)
    rel = run.object_in_tcp() - run.grasp_rel if run.grasp_rel is not None else np.zeros(3)
    print(f"step {i:2d} {s.kind:7s} t {t0:5.2f}-{run.data.time:5.2f} table F {st['f']:6.1f} N @{st['ft']:.2f} depth {st['d']*1e3:4.2f} mm pads {st['pad'][0]:5.1f}/{st['pad'][1]:5.1f} N slip {np.linalg.norm(rel)*1e3:5.2f} mm z {run.data.qpos[run.oq+2]:.4f}")
execution._do_step = do
res = execution.execute_plan(plan, problem, cfg)
print(res.success, res.reason, getattr(res, "set_down_stops", None))
