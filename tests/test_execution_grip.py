"""Issue 17 item 5: the fingers grip with the Franka Hand's force (70 N a pad) once closed.

A 1.5 kg box (half the Panda's payload) carried in a top-down grasp: with the position actuator's
squeeze alone (about 5 N a pad) it slides out of the fingers; with the force-controlled grip it
stays put within a millimetre. Real MuJoCo physics, friction only (no welds).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from test_plan import box_problem, make_plan, pick_place_parts, pick_place_steps

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion import execution
from mjx_reorient.motion.execution import ExecConfig, execute_plan
from mjx_reorient.motion.trajectory import time_plan


@pytest.fixture(scope="module")
def heavy():
    p = box_problem()
    mass = 1.5
    obj = dataclasses.replace(p.obj, mass=mass, inertia=p.obj.inertia * (mass / p.obj.mass))
    q = dataclasses.replace(p, obj=obj)
    return q, make_plan(q, pick_place_steps(pick_place_parts(p)))


def _run(plan, problem, cfg, trajectory=None):
    """execute_plan, also returning the largest slip [m] of the held object in the tcp frame and
    the pads' summed normal force [N] (each pad) at the end of the first grasp."""
    seen = {"slip": 0.0, "force": None}
    step = execution._Runner.step
    grasp_end = execution._Runner._grasp_end

    def probe_step(self):
        step(self)
        if self.grasp_rel is not None:
            s = float(np.linalg.norm(self.object_in_tcp() - self.grasp_rel))
            seen["slip"] = max(seen["slip"], s)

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
    return res, seen["slip"], seen["force"]


def test_position_squeeze_alone_drops_heavy_box(heavy):
    problem, plan = heavy
    res, _, force = _run(plan, problem, ExecConfig(grip_force=None))
    assert max(force) < 15.0  # about kp * grasp_squeeze / 2 = 5 N a pad
    assert not res.success and res.object_dropped, res.reason


def test_force_grip_holds_heavy_box(heavy):
    problem, plan = heavy
    res, slip, force = _run(plan, problem, ExecConfig())
    assert res.success, res.reason
    assert min(force) > 0.9 * 70.0 and max(force) < 1.1 * 70.0, force
    assert slip < 1e-3, slip  # the 2 cm slip tolerance is not even approached


def test_force_grip_on_a_timed_trajectory(heavy):
    problem, plan = heavy
    traj = time_plan(plan.steps, problem.robot_q)
    res, slip, force = _run(plan, problem, ExecConfig(), trajectory=traj)
    assert res.success, res.reason
    assert min(force) > 0.9 * 70.0, force
    assert slip < 2e-3, slip
    weak, _, _ = _run(plan, problem, ExecConfig(grip_force=None), trajectory=traj)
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
