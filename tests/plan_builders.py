"""Plans of the tests: a real pick-and-place of a box, built by a small damped-least-squares IK
(``mujoco.mj_jacSite``) on the scene: approach from above to 10 cm over the box, straight down,
grasp, lift, carry to a goal a few cm away with the same orientation, set down, release, retreat;
and its variants (an early release, a move into the table, two stages). ``tests/test_plan.py``,
the execution, trajectory, render, view and CLI tests share them."""

from __future__ import annotations

import mujoco
import numpy as np

from mjx_reorient.geometry import matrix_to_quat, pose_to_matrix
from mjx_reorient.motion.costs import path_cost, plan_metric, resample_path
from mjx_reorient.motion.plan import Plan, Step
from mjx_reorient.world import robot
from mjx_reorient.world.library import load_library_object
from mjx_reorient.world.placements import stable_placements
from mjx_reorient.world.problem import Clutter, Problem
from mjx_reorient.world.scene import Scene

BOX = "box_05"
"""A cube of about 4.3 cm: fits between the open fingers (8 cm) with room to spare."""


def box_problem(dy: float = 0.08, clutter: tuple[Clutter, ...] = ()) -> Problem:
    """The box at (0.5, 0) on an empty table (or ``clutter``), goal ``dy`` [m] further along +y."""
    obj = load_library_object(BOX)
    sp = stable_placements(obj)
    start = np.array([0.5, 0.0, sp.heights[0], *matrix_to_quat(sp.rotations[0])])
    goal = start.copy()
    goal[1] += dy
    return Problem(
        obj=obj,
        start_pose=start,
        goal_pose=goal,
        clutter=clutter,
        robot_q=robot.HOME_Q.copy(),
        object_source={"library": BOX},
    )


class _IK:
    """Damped least squares on the tcp site of the scene's arm (position and orientation)."""

    def __init__(self, problem: Problem):
        self.scene = Scene(problem)
        m = self.model = self.scene.model
        self.data = mujoco.MjData(m)
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        self.dof = np.array(
            [
                m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                for j in robot.ARM_JOINTS
            ]
        )

    def solve(self, pos, rot, q0, iters: int = 300, damping: float = 1e-4) -> np.ndarray:
        m, d = self.model, self.data
        q = np.array(q0, dtype=float)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iters):
            d.qpos[self.scene.arm_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            r = d.site_xmat[self.site].reshape(3, 3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (rot @ r.T).reshape(-1))
            er = np.zeros(3)
            mujoco.mju_quat2Vel(er, quat, 1.0)
            e = np.concatenate([pos - d.site_xpos[self.site], er])
            if np.linalg.norm(e) < 1e-7:
                return q
            mujoco.mj_jacSite(m, d, jp, jr, self.site)
            j = np.vstack([jp[:, self.dof], jr[:, self.dof]])
            q = np.clip(
                q + j.T @ np.linalg.solve(j @ j.T + damping * np.eye(6), e),
                robot.JOINT_LOWER,
                robot.JOINT_UPPER,
            )
        raise AssertionError(f"test IK did not converge to {pos}")

    def line(self, p0, p1, rot, q0) -> np.ndarray:
        """Joint path of the tcp moving straight from ``p0`` to ``p1`` (5 mm steps), resampled."""
        n = max(2, int(np.ceil(np.linalg.norm(np.subtract(p1, p0)) / 0.005)) + 1)
        qs, q = [], q0
        for t in np.linspace(0.0, 1.0, n):
            q = self.solve(np.asarray(p0) + t * (np.subtract(p1, p0)), rot, q)
            qs.append(q)
        return resample_path(np.array(qs))


def pick_place_parts(
    problem: Problem, grasp_dz: float = 0.0, lift: float = 0.10, carry_dz: float = 0.0
) -> dict:
    """Joint paths of a top-down pick and place of the box (fingers closing along world x).

    Args:
        grasp_dz: raise the grasp point by this much [m] above the box centre.
        lift: height [m] of the pre-grasp / carry above the grasp point.
        carry_dz: lower the carry (above the table) by this much [m]; with ``lift = carry_dz``
            the box is dragged along the table.

    Returns:
        ``{"to_pre", "down", "up", "over", "set_down", "retreat"}`` paths (N, 7) and ``width`` [m].
    """
    ik = _IK(problem)
    rot = np.column_stack(
        [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    )  # hand y = world x, z down
    t = pose_to_matrix(problem.start_pose)
    world = problem.obj.support @ t[:3, :3].T
    width = float(np.ptp(world[:, 0]))
    c = problem.start_pose[:3] + [0.0, 0.0, grasp_dz]
    g = problem.goal_pose[:3] + [0.0, 0.0, grasp_dz]
    up = np.array([0.0, 0.0, lift])
    q_pre = ik.solve(c + up, rot, robot.HOME_Q)
    parts = {"to_pre": resample_path(np.array([problem.robot_q, q_pre]))}
    parts["down"] = ik.line(c + up, c, rot, q_pre)
    top = np.array([0.0, 0.0, lift - carry_dz])
    parts["up"] = ik.line(c, c + top, rot, parts["down"][-1])
    parts["over"] = ik.line(c + top, g + top, rot, parts["up"][-1])
    parts["set_down"] = ik.line(g + top, g, rot, parts["over"][-1])
    parts["retreat"] = ik.line(g, g + up, rot, parts["set_down"][-1])
    parts["width"] = width
    parts["ik"] = ik
    parts["rot"] = rot
    return parts


def pick_place_steps(parts: dict) -> list[Step]:
    carry = np.concatenate([parts["up"], parts["over"][1:], parts["set_down"][1:]])
    return [
        Step.move(parts["to_pre"]),
        Step.move(parts["down"]),
        Step.grasp(parts["width"]),
        Step.move(carry, holding=True),
        Step.release(),
        Step.move(parts["retreat"]),
    ]


def make_plan(problem: Problem, steps: list[Step], **kw) -> Plan:
    moves = [s for s in steps if s.kind == "move"]
    return Plan(
        status="solved",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
        steps=steps,
        cost=plan_metric([path_cost(s.q) for s in moves]),
        time_s=0.1,
        first_solution_s=0.05,
        anytime=[[0.05, 200.0], [0.1, 150.0]],
        solver="test",
        stats={"n": np.int64(3)},
        **kw,
    )


def early_release_steps(parts: dict) -> list[Step]:
    """Releases the box right after lifting it 10 cm (then moves on as if carrying it)."""
    rest = np.concatenate([parts["up"][-1:], parts["over"][1:], parts["set_down"][1:]])
    return [
        Step.move(parts["to_pre"]),
        Step.move(parts["down"]),
        Step.grasp(parts["width"]),
        Step.move(parts["up"], holding=True),
        Step.release(),
        Step.move(rest),
        Step.move(parts["retreat"]),
    ]


def into_table_steps(parts: dict) -> list[Step]:
    """The valid plan plus a final move that pushes the open fingers 1 cm into the table."""
    ik, rot = parts["ik"], parts["rot"]
    q_end = parts["retreat"][-1]
    ik.data.qpos[ik.scene.arm_qpos] = q_end
    mujoco.mj_kinematics(ik.model, ik.data)
    p = ik.data.site_xpos[ik.site].copy()
    low = np.array([0.45, -0.15, 0.0])  # tcp at the table top: the fingertips 1 cm below it
    over = ik.line(p, low + [0, 0, 0.1], rot, q_end)
    path = np.concatenate([over, ik.line(low + [0, 0, 0.1], low, rot, over[-1])[1:]])
    return pick_place_steps(parts) + [Step.move(path)]


def two_stage_steps(problem: Problem, mid_dy: float = 0.04) -> tuple[list[Step], np.ndarray]:
    """Pick and place at an intermediate pose ``mid_dy`` [m] along +y, then on to the goal.

    Returns:
        The steps and the intermediate pose (7,).
    """
    mid = problem.start_pose.copy()
    mid[1] += mid_dy
    first = Problem(
        obj=problem.obj,
        start_pose=problem.start_pose,
        goal_pose=mid,
        robot_q=problem.robot_q,
        object_source=problem.object_source,
    )
    a = pick_place_parts(first)
    second = Problem(
        obj=problem.obj,
        start_pose=mid,
        goal_pose=problem.goal_pose,
        robot_q=a["retreat"][-1],
        object_source=problem.object_source,
    )
    b = pick_place_parts(second)
    return pick_place_steps(a) + pick_place_steps(b), mid
