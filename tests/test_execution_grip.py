"""Issue 17 item 5: the fingers grip with the Franka Hand's force (70 N a pad) once closed.

A 1.5 kg box (half the Panda's payload) carried in a top-down grasp: with the position actuator's
squeeze alone (about 5 N a pad) it slides out of the fingers; with the force-controlled grip it
stays put within a millimetre. Real MuJoCo physics, friction only (no welds). And the arm's
targets ramp their speed up and down at a move's ends (``max_joint_accel``), so a set-down does not
end at full speed with the object driven into the table.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import execution
from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.motion.execution_grip import timed_targets
from mjx_reorient.motion.trajectory import time_plan


@pytest.fixture(scope="module")
def heavy():
    p = box_problem()
    mass = 1.5
    obj = dataclasses.replace(p.obj, mass=mass, inertia=p.obj.inertia * (mass / p.obj.mass))
    q = dataclasses.replace(p, obj=obj)
    return q, make_plan(q, pick_place_steps(pick_place_parts(p)))


def _run(plan, problem, cfg, trajectory=None):
    """execute_plan, also returning the largest slip [m] of the held object in the tcp frame, the
    pads' summed normal force [N] (each pad) at the end of the first grasp and the deepest
    object-table contact [m] while the object is held."""
    seen = {"slip": 0.0, "force": None, "table": 0.0}
    step = execution._Runner.step
    grasp_end = execution._Runner._grasp_end

    def probe_step(self):
        step(self)
        if self.grasp_rel is not None:
            s = float(np.linalg.norm(self.object_in_tcp() - self.grasp_rel))
            seen["slip"] = max(seen["slip"], s)
        if self.state != execution.ContactState.FREE:
            for i in range(self.data.ncon):
                c = self.data.contact[i]
                pair = {int(c.geom1), int(c.geom2)}
                if self.scene.table_geom in pair and any(self.is_object[g] for g in pair):
                    seen["table"] = max(seen["table"], -float(c.dist))

    def probe_end(self):
        grasp_end(self)
        if seen["force"] is None:
            m, d, f6 = self.model, self.data, np.zeros(6)
            tot = [0.0, 0.0]
            for i in range(d.ncon):
                c = d.contact[i]
                for k, pads in enumerate(self.pad_sets):
                    if (c.geom1 in pads and self.is_object[c.geom2]) or (
                        c.geom2 in pads and self.is_object[c.geom1]
                    ):
                        mujoco.mj_contactForce(m, d, i, f6)
                        tot[k] += f6[0]
            seen["force"] = tot

    execution._Runner.step = probe_step
    execution._Runner._grasp_end = probe_end
    try:
        res = execute_plan(plan, problem, cfg, trajectory=trajectory)
    finally:
        execution._Runner.step = step
        execution._Runner._grasp_end = grasp_end
    return res, seen["slip"], seen["force"], seen["table"]


def test_position_squeeze_alone_drops_heavy_box(heavy):
    problem, plan = heavy
    res, _, force, _ = _run(plan, problem, ExecConfig(grip_force=None))
    assert max(force) < 15.0  # about kp * grasp_squeeze / 2 = 5 N a pad
    assert not res.success and res.object_dropped, res.reason


def test_force_grip_holds_heavy_box(heavy):
    problem, plan = heavy
    res, slip, force, _ = _run(plan, problem, ExecConfig())
    assert res.success, res.reason
    assert min(force) > 0.9 * 70.0 and max(force) < 1.1 * 70.0, force
    assert slip < 1e-3, slip  # the 2 cm slip tolerance is not even approached


def test_force_grip_on_a_timed_trajectory(heavy):
    problem, plan = heavy
    traj = time_plan(plan.steps, problem.robot_q)
    res, slip, force, _ = _run(plan, problem, ExecConfig(), trajectory=traj)
    assert res.success, res.reason
    assert min(force) > 0.9 * 70.0, force
    assert slip < 2e-3, slip
    weak, _, _, _ = _run(plan, problem, ExecConfig(grip_force=None), trajectory=traj)
    assert not weak.success and weak.object_dropped, weak.reason


def test_release_returns_to_position_control(heavy):
    """After the release the fingers open again (the force mode does not outlive the grasp)."""
    problem, plan = heavy
    box = box_problem()
    res = execute_plan(make_plan(box, plan.steps), box, ExecConfig())
    assert res.success, res.reason  # the light box is let go at its goal and stays there


def test_grip_force_validated():
    for bad in (0.0, -5.0, float("nan"), "70"):
        with pytest.raises(InvalidConfig, match="grip_force"):
            ExecConfig(grip_force=bad)
    with pytest.raises(InvalidConfig, match="grip_ramp"):
        ExecConfig(grip_ramp=-0.1)
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(InvalidConfig, match="max_joint_accel"):
            ExecConfig(max_joint_accel=bad)


def test_timed_targets_ramp():
    path = np.array([[0.0] * 7, [0.5, 0.2, 0, 0, 0, 0, 0], [1.0, 0.2, 0, 0, 0, 0, 0]])
    dt = 0.002
    flat = np.array(list(timed_targets(path, 1.0, None, dt)))
    assert len(flat) == 500 and np.allclose(flat[-1], path[-1])
    v = np.diff(np.vstack([path[:1], flat]), axis=0) / dt
    assert v[0, 0] == pytest.approx(1.0) and v[-1, 0] == pytest.approx(1.0)  # full speed to the end
    ramp = np.array(list(timed_targets(path, 1.0, 5.0, dt)))
    assert np.allclose(ramp[-1], path[-1]) and len(ramp) == 600  # + speed / accel = 0.2 s
    v = np.diff(np.vstack([path[:1], ramp]), axis=0) / dt
    assert np.abs(v[0]).max() < 0.02 and np.abs(v[-1]).max() < 0.02  # starts and ends at rest
    assert np.abs(v).max() == pytest.approx(1.0, abs=1e-6)
    # the fastest joint accelerates at 5 rad/s^2 (the other's speed still turns at the corner)
    assert np.abs(np.diff(v[:, 0]) / dt).max() < 5.0 + 1e-3
    short = np.array(list(timed_targets(np.array([[0.0] * 7, [0.05] * 7]), 1.0, 5.0, dt)))
    assert np.allclose(short[-1], 0.05) and len(short) == 100  # a triangle: 2 sqrt(0.05 / 5)


def test_speed_ramp_softens_the_set_down(heavy):
    """Without the ramp the carried box reaches the table at full speed and is driven into it."""
    problem, plan = heavy
    _, _, _, deep = _run(plan, problem, ExecConfig(max_joint_accel=None))
    res2, _, _, soft = _run(plan, problem, ExecConfig())
    assert res2.success, res2.reason
    assert soft < 0.5e-3 and deep > 2 * soft, (deep, soft)
