"""The kinematic plan checker: replay a plan on its scene and list every rule it breaks.

:func:`check_plan` poses the problem's scene at every waypoint and at points at most
``check_step`` apart between them (MuJoCo ``mj_kinematics`` + ``mj_collision``, no dynamics) and
judges the reported contacts with the scene's one
:class:`~mjx_reorient.motion.contacts.ContactPolicy`, in the gripper's state (free, holding,
holding while lifting off / setting down). See :func:`check_plan` for the other rules (continuity,
limits, grasps, releases, the goal).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from mjx_reorient.geometry import invert, matrix_to_pose, pose_to_matrix
from mjx_reorient.motion.contacts import ContactPolicy, ContactState, Violation
from mjx_reorient.motion.costs import path_cost, plan_metric
from mjx_reorient.motion.plan import Plan, Step, _fail, _json_ready, pose_error
from mjx_reorient.world import placements, robot
from mjx_reorient.world.problem import Problem

__all__ = ["CheckConfig", "CheckReport", "PlanChecker", "check_plan", "pose_error"]


@dataclass(frozen=True)
class CheckConfig:
    """Tolerances of :func:`check_plan`."""

    continuity_tol: float = 1e-6
    """Largest |difference| per joint in [rad] between a move's first waypoint and where the arm is."""
    limit_tol: float = 1e-6
    """Slack in [rad] on the joint limits."""
    max_waypoint_step: float = 0.05
    """Largest L2 distance in [rad] between consecutive waypoints of a move."""
    check_step: float = 0.01
    """Interpolation step in [rad] (L2) of the collision checks between waypoints."""
    contact_tol: float = 0.0
    """Contacts count only if they penetrate deeper than this, in [m]."""
    grasp_gap_tol: float = 0.004
    """Largest gap in [m] between each finger pad and the object at a grasp."""
    grasp_penetration_tol: float = 0.005
    """Largest penetration in [m] of a finger pad into the object at a grasp."""
    rest_tol: float = 0.002
    """A released object rests if its lowest point is within this of the table top, in [m]."""
    table_touch_depth: float = 0.003
    """While carried, the object may touch the table only if its lowest point is at most this far
    below the table top, in [m] ..."""
    lift_radius: float = 0.02
    """... and its origin is within this horizontal distance in [m] of where it was picked up or
    where it is set down (lifting off and setting down)."""
    release_pos_tol: float = 0.01
    """Largest distance in [m] of each release pose from its planned placement."""
    release_rot_tol: float = math.radians(5.0)
    """Largest angle in [rad] of each release pose from its planned placement."""
    goal_pos_tol: float = 0.01
    """Largest distance in [m] of the final object pose from the goal."""
    goal_rot_tol: float = math.radians(10.0)
    """Largest angle in [rad] of the final object pose from the goal."""
    pose_match_tol: float = 1e-6
    """Largest difference between the plan's start/goal poses and the problem's."""
    max_errors: int = 50
    """Errors listed at most; further ones are counted."""

    def __post_init__(self):
        from mjx_reorient.errors import InvalidConfig

        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"CheckConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.check_step <= 0 or self.max_waypoint_step <= 0:
            raise InvalidConfig("CheckConfig.check_step and max_waypoint_step must be positive")


@dataclass
class CheckReport:
    """Outcome of :func:`check_plan`."""

    ok: bool
    """True iff the plan broke no rule."""
    errors: list[str]
    """One line per broken rule, naming the step index and waypoint (at most ``max_errors``)."""
    stats: dict
    """``n_steps``, ``n_moves``, ``n_waypoints``, ``n_configs_checked``, ``joint_path_rad``
    (summed L2 length of all moves), ``move_cost`` (:func:`~mjx_reorient.motion.costs.plan_metric` of
    the moves' path costs), ``n_releases``, ``final_pos_err`` [m], ``final_rot_err`` [rad],
    ``n_errors`` (including unlisted ones), ``check_time_s`` [s]."""

    def raise_if_invalid(self) -> None:
        """Raise InvalidPlan with the first error (and how many more) unless ``ok``."""
        if not self.ok:
            more = self.stats.get("n_errors", len(self.errors)) - 1
            raise _fail(self.errors[0] + (f" (and {more} more)" if more > 0 else ""))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"ok": self.ok, "errors": list(self.errors), "stats": _json_ready(self.stats)}


class PlanChecker:
    """Kinematic replay of a plan on a problem's scene; host-side state and ids, built once.

    Args:
        problem: the problem.
        config: tolerances.
        scene: the problem's :class:`~mjx_reorient.world.scene.Scene` (built if None).
    """

    def __init__(self, problem: Problem, config: CheckConfig = CheckConfig(), scene=None):
        from mjx_reorient.world.scene import Scene

        self.cfg = config
        self.problem = problem
        self.scene = scene if scene is not None else Scene(problem)
        m = self.model = self.scene.model
        self.data = mujoco.MjData(m)
        self.data.qpos[:] = m.qpos0  # set_state writes every qpos before each check
        self.tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.TCP_SITE)
        self.policy = ContactPolicy.of(self.scene, config.table_touch_depth)
        self.left_pads, self.right_pads = self.policy.pads
        self.table_h = problem.table.height
        self.support = problem.obj.support
        self.errors: list[str] = []
        self.n_errors = 0
        self.n_configs = 0

    # -- state --------------------------------------------------------------------------------

    def set_state(
        self, q, finger: float, obj_T: np.ndarray | None, grasp_T: np.ndarray | None
    ) -> np.ndarray:
        """Pose the scene; with ``grasp_T`` the object follows the tcp. Returns the object's (4, 4)."""
        d = self.data
        d.qpos[self.scene.arm_qpos] = q
        d.qpos[self.scene.finger_qpos] = finger
        if grasp_T is not None:
            mujoco.mj_kinematics(self.model, d)
            obj_T = self.tcp_T() @ grasp_T
        a = self.scene.object_qpos
        d.qpos[a : a + 3] = obj_T[:3, 3]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(obj_T[:3, :3]).reshape(-1))
        d.qpos[a + 3 : a + 7] = quat
        mujoco.mj_kinematics(self.model, d)
        return obj_T

    def tcp_T(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.data.site_xmat[self.tcp].reshape(3, 3)
        t[:3, 3] = self.data.site_xpos[self.tcp]
        return t

    def lowest(self, obj_T: np.ndarray) -> float:
        """z [m] of the object's lowest point at pose ``obj_T``."""
        return float((self.support @ obj_T[2, :3] + obj_T[2, 3]).min())

    # -- reporting ----------------------------------------------------------------------------

    def error(self, msg: str) -> None:
        self.n_errors += 1
        if len(self.errors) < self.cfg.max_errors:
            self.errors.append(msg)

    # -- contacts -----------------------------------------------------------------------------

    def violations(self, state: ContactState) -> list[Violation]:
        """The contacts of the posed scene that the policy counts in ``state``, deepest first.

        Contacts count when they penetrate deeper than ``contact_tol``.
        """
        mujoco.mj_collision(self.model, self.data)
        return self.policy.violations(self.data, state, max_dist=-self.cfg.contact_tol)

    def violations_at(
        self,
        q: np.ndarray,
        finger: float,
        object_pose: np.ndarray,
        t_tcp_object: np.ndarray | None = None,
        table_contact: bool = False,
    ) -> list[Violation]:
        """Counted contacts of one configuration (for tests and debugging).

        Args:
            q: (7,) arm configuration [rad].
            finger: finger joint value [m] (half the pad gap).
            object_pose: (7,) pose of the object where it rests (ignored when holding).
            t_tcp_object: (4, 4) object pose in the tcp frame while holding; None: not holding.
            table_contact: while holding, tolerate object-table contact (lifting off).
        """
        grasp_T = None if t_tcp_object is None else np.asarray(t_tcp_object, float)
        self.set_state(q, finger, pose_to_matrix(object_pose), grasp_T)
        return self.violations(_state(grasp_T is not None, table_contact))

    # -- steps --------------------------------------------------------------------------------

    def check_move(
        self, i: int, step: Step, q_now, finger, obj_T, grasp_T, spots
    ) -> tuple[np.ndarray, np.ndarray]:
        """Check one move; returns the arm configuration and object pose at its end."""
        cfg = self.cfg
        q = step.q
        tag = f"step {i} (move{', holding' if grasp_T is not None else ''})"
        if step.holding != (grasp_T is not None):
            state = "holds" if grasp_T is not None else "does not hold"
            self.error(
                f"{tag}: says holding={str(step.holding).lower()} but the robot {state} the object"
            )
        jump = np.abs(q[0] - q_now)
        if jump.max() > cfg.continuity_tol:
            j = int(np.argmax(jump))
            self.error(
                f"{tag}: waypoint 0 does not start where the robot is (joint{j + 1} off by {jump[j]:.6f} rad)"
            )
        lo, hi = robot.JOINT_LOWER - cfg.limit_tol, robot.JOINT_UPPER + cfg.limit_tol
        bad = np.nonzero(np.any((q < lo) | (q > hi), axis=1))[0]
        if len(bad):
            k = int(bad[0])
            j = int(np.nonzero((q[k] < lo) | (q[k] > hi))[0][0])
            self.error(
                f"{tag}: waypoint {k} has joint{j + 1} = {q[k, j]:.4f} rad outside its limits "
                f"[{robot.JOINT_LOWER[j]:.4f}, {robot.JOINT_UPPER[j]:.4f}] ({len(bad)} waypoints out of limits)"
            )
        seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
        far = np.nonzero(seg > cfg.max_waypoint_step + 1e-12)[0]
        if len(far):
            k = int(far[0])
            self.error(
                f"{tag}: waypoints {k} and {k + 1} are {seg[k]:.4f} rad apart (max {cfg.max_waypoint_step} rad; "
                f"{len(far)} such gaps)"
            )
        seen: set[str] = set()
        for k in range(len(q)):
            nsub = 1 if k == len(q) - 1 else max(1, int(math.ceil(seg[k] / cfg.check_step - 1e-9)))
            for s in range(nsub):
                t = s / nsub
                qk = q[k] if s == 0 else q[k] + t * (q[k + 1] - q[k])
                cur_T = self.set_state(qk, finger, obj_T, grasp_T)
                self.n_configs += 1
                table_ok = False
                if grasp_T is not None:
                    low = self.lowest(cur_T)
                    near = min(float(np.linalg.norm(cur_T[:2, 3] - p[:2])) for p in spots)
                    table_ok = (
                        low >= self.table_h - cfg.table_touch_depth and near <= cfg.lift_radius
                    )
                for v in self.violations(_state(grasp_T is not None, table_ok)):
                    if v.rule in seen:
                        continue
                    seen.add(v.rule)
                    where = (
                        f"waypoint {k}"
                        if s == 0
                        else f"between waypoints {k} and {k + 1} (at {t:.2f})"
                    )
                    self.error(f"{tag}: {where}: {self.policy.describe(v)}")
        end_T = self.set_state(q[-1], finger, obj_T, grasp_T)
        return q[-1].copy(), end_T

    def check_grasp(self, i: int, step: Step, q_now, obj_T) -> bool:
        """Check the fingers at ``width / 2`` touch the object from both sides."""
        cfg, m, d = self.cfg, self.model, self.data
        w = float(step.width)
        tag = f"step {i} (grasp)"
        if not 0.0 <= w <= robot.MAX_OPENING + 1e-9:
            self.error(f"{tag}: width {w:.4f} m outside [0, {robot.MAX_OPENING}] m")
            return False
        self.set_state(q_now, w / 2, obj_T, None)
        ok = True
        fromto = np.zeros(6)
        for side, pads in (("left", self.left_pads), ("right", self.right_pads)):
            dist = min(
                mujoco.mj_geomDistance(m, d, p, o, 0.1, fromto)
                for p in pads
                for o in self.scene.object_geoms
            )
            if dist > cfg.grasp_gap_tol:
                self.error(
                    f"{tag}: {side} finger is {dist * 1000:.1f} mm from the object (max {cfg.grasp_gap_tol * 1000:.1f} mm)"
                )
                ok = False
            elif dist < -cfg.grasp_penetration_tol:
                self.error(
                    f"{tag}: {side} finger penetrates the object by {-dist * 1000:.1f} mm at width {w:.4f} m "
                    f"(max {cfg.grasp_penetration_tol * 1000:.1f} mm)"
                )
                ok = False
        if ok and not self._object_between_pads():
            self.error(f"{tag}: the object is not between the finger pads")
            ok = False
        for v in self.violations(ContactState.HOLDING_ON_TABLE):
            self.error(f"{tag}: {self.policy.describe(v)}")
            ok = False
        return ok

    def _object_between_pads(self) -> bool:
        """Whether rays along the closing direction, across the pad faces, hit the object."""
        m, d = self.model, self.data
        lp, rp = self.left_pads[0], self.right_pads[0]
        cl, cr = d.geom_xpos[lp].copy(), d.geom_xpos[rp].copy()
        gap = float(np.linalg.norm(cr - cl))
        if gap < 1e-9:
            return False
        u = (cr - cl) / gap
        zl = d.geom_xmat[lp].reshape(3, 3)[:, 2]
        hz = float(m.geom_size[lp][2]) if m.geom_type[lp] == mujoco.mjtGeom.mjGEOM_BOX else 0.0
        for s in np.linspace(-0.9, 0.9, 7) * hz:
            pnt = cl + s * zl
            for o in self.scene.object_geoms:
                if m.geom_type[o] == mujoco.mjtGeom.mjGEOM_MESH:
                    x = mujoco.mj_rayMesh(m, d, int(o), pnt, u)
                else:
                    x = mujoco.mj_rayGeom(
                        d.geom_xpos[o], d.geom_xmat[o], m.geom_size[o], pnt, u, m.geom_type[o]
                    )
                if 0.0 <= x <= gap:
                    return True
        return False

    def check_release(self, i: int, obj_T: np.ndarray, k: int, expected: list[np.ndarray]) -> None:
        cfg = self.cfg
        tag = f"step {i} (release {k})"
        pose = matrix_to_pose(obj_T)
        table = self.problem.table
        why = placements.check_resting(self.problem.obj, pose, table.height, tol=cfg.rest_tol)
        if why is not None:
            self.error(
                f"{tag}: the released object does not rest on the table: {why} (tolerance {cfg.rest_tol * 1000:.0f} mm)"
            )
        else:
            pts = self.support @ obj_T[:3, :3].T + obj_T[:3, 3]
            low = pts[pts[:, 2] <= pts[:, 2].min() + cfg.rest_tol]
            if not np.all(table.contains_xy(low[:, :2])):
                self.error(f"{tag}: the released object is not on the table top")
            elif (
                placements.support_margin(self.problem.obj, pose, table.height, tol=cfg.rest_tol)
                <= 0
            ):
                self.error(
                    f"{tag}: the released object would tip over (centre of mass outside its support)"
                )
        if k >= len(expected):
            self.error(
                f"{tag}: one release too many (the plan has {len(expected) - 1} reorientation poses and the goal)"
            )
            return
        dp, dr = pose_error(pose, expected[k])
        what = "the goal pose" if k == len(expected) - 1 else f"reorientation_poses[{k}]"
        if dp > cfg.release_pos_tol or dr > cfg.release_rot_tol:
            self.error(
                f"{tag}: the object is released {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from {what} "
                f"(max {cfg.release_pos_tol * 1000:.0f} mm / {math.degrees(cfg.release_rot_tol):.0f} deg)"
            )

    def check_open(self, i: int, q_now, finger: float, obj_T) -> None:
        """After a release the opened fingers must be clear of everything."""
        self.set_state(q_now, finger, obj_T, None)
        for v in self.violations(ContactState.FREE):
            self.error(f"step {i} (release): with the fingers open, {self.policy.describe(v)}")


def check_plan(
    plan: Plan, problem: Problem, config: CheckConfig = CheckConfig(), scene=None
) -> CheckReport:
    """Validate a plan kinematically against the problem's scene (no dynamics).

    The scene is :class:`mjx_reorient.world.scene.Scene` of ``problem`` (or ``scene``); each
    configuration is checked with MuJoCo's ``mj_kinematics`` + ``mj_collision`` and its contacts
    are judged by the scene's :class:`~mjx_reorient.motion.contacts.ContactPolicy`. The rules
    (tolerances in :class:`CheckConfig`):

    * A ``no_solution`` plan is valid iff it has no steps and a reason (it is a well-formed
      answer, not a solution: the CLI's ``check`` exits 1 on it). A solved plan has steps, and
      its start and goal poses are the problem's.
    * Contacts count when MuJoCo reports them deeper than ``contact_tol`` (0: any penetration)
      and the policy counts their pair in the gripper's state.
    * The first move starts at the problem's ``robot_q`` and each move where the arm stopped
      (``continuity_tol`` per joint); every waypoint is within the joint limits; consecutive
      waypoints are at most ``max_waypoint_step`` apart (L2); the straight lines between them are
      checked every ``check_step`` (L2).
    * Not holding (``FREE``; fingers at full opening before the first grasp, else at the last
      release's opening): no robot geom touches the table, clutter, the object (pads included)
      or another robot link.
    * A grasp needs ``0 <= width <= 0.08`` m; at ``width / 2`` per finger each finger pad is
      within ``grasp_gap_tol`` of the object (or penetrates it by at most
      ``grasp_penetration_tol``, by ``mujoco.mj_geomDistance``), rays along the closing direction
      across the pads hit the object, and only the pads touch it (palm and links never). The
      grasp fixes the object-in-tcp transform from the current object and ``tcp`` poses.
    * Holding (``HOLDING``): the object moves rigidly with the ``tcp``; the robot never touches
      table or clutter (nor itself), the object never touches clutter nor a robot geom other
      than the pads, and it may touch the table only while lifting off or setting down
      (``HOLDING_ON_TABLE``), defined as: its lowest point is at most ``table_touch_depth``
      below the table top and its origin is within ``lift_radius`` (horizontally) of its
      pick-up pose or of its pose at the next release.
    * A release (only while holding) leaves the object resting: lowest point within ``rest_tol``
      of the table top, on the table, centre of mass over its support. The k-th release pose is
      ``reorientation_poses[k]`` (the last one ``goal_pose``) within ``release_pos_tol`` /
      ``release_rot_tol``; then, with the fingers open, no robot geom touches anything.
    * The plan ends with the object released, after exactly ``len(reorientation_poses) + 1``
      releases, within ``goal_pos_tol`` / ``goal_rot_tol`` of the goal.

    Args:
        plan: the plan.
        problem: the problem it claims to solve.
        config: tolerances.
        scene: the problem's scene, if already built (e.g. by
            :func:`~mjx_reorient.motion.plan.load_plan_scene`).

    Returns:
        A :class:`CheckReport`; errors name the step index and waypoint.
    """
    t0 = time.perf_counter()
    errors: list[str] = []
    stats: dict = {"n_steps": len(plan.steps), "n_moves": len(plan.moves)}
    if plan.status == "no_solution":
        if plan.steps:
            errors.append(f"a no_solution plan must have no steps (it has {len(plan.steps)})")
        if not plan.reason.strip():
            errors.append("a no_solution plan needs a reason")
        dp, dr = pose_error(problem.start_pose, problem.goal_pose)  # the object stays put
        stats.update(
            n_waypoints=0,
            n_configs_checked=0,
            joint_path_rad=0.0,
            move_cost=None,
            n_releases=0,
            final_pos_err=dp,
            final_rot_err=dr,
            n_errors=len(errors),
            check_time_s=time.perf_counter() - t0,
        )
        return CheckReport(ok=not errors, errors=errors, stats=stats)

    ck = PlanChecker(problem, config, scene)
    if not plan.steps:
        ck.error("a solved plan has no steps")
    for name, a, b in (
        ("start_pose", plan.start_pose, problem.start_pose),
        ("goal_pose", plan.goal_pose, problem.goal_pose),
    ):
        dp, dr = pose_error(a, b)
        if dp > config.pose_match_tol or dr > math.sqrt(config.pose_match_tol):
            ck.error(
                f"plan: {name} differs from the problem's by {dp * 1000:.3f} mm / {math.degrees(dr):.3f} deg"
            )

    expected = [*plan.reorientation_poses, problem.goal_pose]
    q = np.asarray(problem.robot_q if problem.robot_q is not None else robot.HOME_Q, dtype=float)
    finger = robot.FINGER_MAX
    obj_T = pose_to_matrix(problem.start_pose)
    grasp_T: np.ndarray | None = None
    pick_pose = obj_T[:3, 3].copy()
    n_release = 0
    for i, step in enumerate(plan.steps):
        if step.kind == "move":
            spots = [pick_pose]
            if grasp_T is not None:
                spots.append(_set_down_spot(ck, plan.steps, i, finger, grasp_T))
            # A declared-but-false holding flag is reported; the replay follows the real state.
            q, obj_T = ck.check_move(i, step, q, finger, obj_T, grasp_T, spots)
            q = step.q[-1].copy()
        elif step.kind == "grasp":
            if grasp_T is not None:
                ck.error(f"step {i} (grasp): the robot already holds the object")
                continue
            ck.check_grasp(i, step, q, obj_T)
            finger = min(max(float(step.width) / 2, 0.0), robot.FINGER_MAX)
            ck.set_state(q, finger, obj_T, None)
            grasp_T = invert(ck.tcp_T()) @ obj_T
            pick_pose = obj_T[:3, 3].copy()
        else:
            if grasp_T is None:
                ck.error(f"step {i} (release): the robot does not hold the object")
                continue
            obj_T = ck.set_state(q, finger, None, grasp_T)
            ck.check_release(i, obj_T, n_release, expected)
            n_release += 1
            grasp_T = None
            w = robot.MAX_OPENING if step.width is None else float(step.width)
            if not 0.0 <= w <= robot.MAX_OPENING + 1e-9:
                ck.error(f"step {i} (release): width {w:.4f} m outside [0, {robot.MAX_OPENING}] m")
            finger = min(max(w / 2, 0.0), robot.FINGER_MAX)
            ck.check_open(i, q, finger, obj_T)
    if plan.steps:
        if grasp_T is not None:
            ck.error("plan: ends while still holding the object")
        if n_release != len(expected):
            ck.error(
                f"plan: {n_release} release(s), expected {len(expected)} "
                f"({len(plan.reorientation_poses)} reorientation pose(s) and the goal)"
            )
    final = matrix_to_pose(obj_T)
    dp, dr = pose_error(final, problem.goal_pose)
    if plan.steps and (dp > config.goal_pos_tol or dr > config.goal_rot_tol):
        ck.error(
            f"plan: the object ends {dp * 1000:.1f} mm / {math.degrees(dr):.1f} deg from the goal pose "
            f"(max {config.goal_pos_tol * 1000:.0f} mm / {math.degrees(config.goal_rot_tol):.0f} deg)"
        )
    moves = plan.moves
    if ck.n_errors > len(ck.errors):
        ck.errors.append(f"... and {ck.n_errors - len(ck.errors)} more error(s)")
    stats.update(
        n_waypoints=int(sum(len(s.q) for s in moves)),
        n_configs_checked=ck.n_configs,
        joint_path_rad=float(
            sum(np.linalg.norm(np.diff(s.q, axis=0), axis=1).sum() for s in moves)
        ),
        move_cost=plan_metric([path_cost(s.q) for s in moves]) if moves else None,
        n_releases=n_release,
        final_pos_err=dp,
        final_rot_err=dr,
        n_errors=ck.n_errors,
        check_time_s=time.perf_counter() - t0,
    )
    return CheckReport(ok=ck.n_errors == 0, errors=ck.errors, stats=stats)


def _set_down_spot(
    ck: PlanChecker, steps, i: int, finger: float, grasp_T: np.ndarray
) -> np.ndarray:
    """Position (3,) of the carried object at the end of the holding moves that start at step ``i``."""
    last = None
    for s in steps[i:]:
        if s.kind != "move":
            break
        last = s
    q_end = last.q[-1]
    return ck.set_state(q_end, finger, None, grasp_T)[:3, 3].copy()


def _state(holding: bool, table_contact: bool) -> ContactState:
    if not holding:
        return ContactState.FREE
    return ContactState.HOLDING_ON_TABLE if table_contact else ContactState.HOLDING
