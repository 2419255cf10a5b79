"""Settings and result of physics execution (:func:`mjx_reorient.motion.execution.execute_plan`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from mjx_reorient.errors import InvalidConfig

__all__ = ["ExecConfig", "ExecResult"]


@dataclass(frozen=True)
class ExecConfig:
    """Settings of :func:`execute_plan`."""

    timestep: float | None = None
    """Physics timestep in [s]; None keeps the model's (0.002 s)."""
    max_joint_speed: float = 1.0
    """Speed limit in [rad/s] of every arm joint; each segment between waypoints lasts
    ``max |dq| / max_joint_speed`` and the actuator targets move linearly along it."""
    max_joint_accel: float | None = 5.0
    """Acceleration in [rad/s^2] of a move's start and end: the targets' speed ramps up from 0
    to ``max_joint_speed`` and back down over ``max_joint_speed / max_joint_accel`` seconds
    (on the path's full-speed time, so the fastest joint accelerates at about this; the Panda's
    published limits are 7.5-20 rad/s^2); None: the targets start and stop at full speed, as a
    robot cannot: a set-down then ends with the object hitting the table at up to 0.7 m/s (3.4 mm
    deep into it under a 70 N grip on novel_dev n046_slab)."""
    converge_tol: float = 2e-3
    """After a move the arm has converged when every joint is within this of the last
    waypoint, in [rad] ..."""
    converge_vel: float = 0.02
    """... and every joint is slower than this, in [rad/s]."""
    converge_timeout: float = 1.5
    """Longest wait in [s] for the arm to converge after a move."""
    grasp_squeeze: float = 0.01
    """At a grasp each finger's target is ``width / 2 - grasp_squeeze`` [m] (at least 0), so the
    position actuator squeezes with about ``kp * grasp_squeeze`` (10 N with kp = 1000 N/m)."""
    grip_force: float | None = 70.0
    """Force in [N] with which each pad presses on the object while it is held, as the Franka
    Hand's force-controlled grasp (70 N continuous, 140 N peak): once the position-controlled
    close has stopped on the object, the ``fingers`` actuator switches to force control (a
    constant closing force ``2 * grip_force`` on the coupled finger joints, plus its damping) and
    ramps to it over ``grip_ramp``; a release switches back to position control. None: position
    control only, the pads then press with ``kp * grasp_squeeze / 2`` (about 5 N), under which
    9 of 40 valid novel_dev plans slipped or turned in the pads."""
    grip_ramp: float = 0.15
    """Time in [s] over which the grip force ramps up after the close (the fingers' ramp stays
    ``close_time``); the grasp ends (the object's place in the hand is taken) after it."""
    close_time: float = 0.25
    """Time in [s] over which the finger target ramps closed."""
    grasp_timeout: float = 1.0
    """Longest wait in [s] after the ramp for the fingers to stop."""
    finger_stop_vel: float = 0.002
    """The fingers have stopped when both are slower than this, in [m/s], for ``stop_time``."""
    stop_time: float = 0.05
    """How long in [s] the fingers must be still to count as stopped."""
    set_down_force: float | None = 20.0
    """Guarded set-down (:mod:`~mjx_reorient.motion.execution_setdown`): a move that ends in a
    release stops where the table's normal force on the held object first exceeds this, in [N]
    (armed once the object is lifted 5 mm and within ``lift_radius`` of the plan's next
    placement), and the arm holds there through the release, as a robot watching its wrist force
    sets down (20 N: the order of the Panda's default contact thresholds; on novel_dev 5 N tipped
    a marginal goal over, 10 N did so on a timed trajectory). None: the move runs to its last
    waypoint whatever the force (a bottle sitting 1.3 mm low in the hand was then pressed 136 N,
    3.3 mm into the table)."""
    release_time: float = 0.4
    """Time in [s] the fingers get to open at a release before the next step."""
    start_settle: float = 0.2
    """Time in [s] simulated before the first step (the object settles onto the table)."""
    final_settle: float = 1.0
    """Time in [s] simulated after the last step before the object's pose is measured."""
    pos_tol: float = 0.01
    """Success: the object ends within this distance of the goal, in [m] ..."""
    rot_tol: float = math.radians(10.0)
    """... and within this angle of the goal orientation, in [rad]."""
    slip_tol: float = 0.02
    """While held, the object counts as dropped if its origin moves this far in the tcp frame,
    in [m], from where the grasp put it."""
    fall_tol: float = 0.02
    """After a release the object counts as dropped if it falls this far, in [m]."""
    pad_loss_time: float = 0.1
    """While carried (from the end of a grasp to the start of its release) the object counts as
    dropped if it touches neither pad, or only one, for this long, in [s]."""
    contact_tol: float = 0.0
    """Contacts count only if they penetrate deeper than this, in [m] (0: any penetration)."""
    lift_radius: float = 0.02
    """While holding, object-table contact is tolerated within this horizontal distance in [m]
    of the pick-up spot and of the plan's next placement (lifting off, setting down) ..."""
    table_tolerance: float = 0.003
    """... up to this penetration, in [m]."""
    impratio: float | None = None
    """``model.opt.impratio`` override (the Panda model sets 10); None keeps the model's."""
    noslip_iterations: int | None = 5
    """``model.opt.noslip_iterations`` override (None keeps the model's, 0). MuJoCo's soft
    contacts let a held object creep under sustained load; the noslip pass removes most of it.
    On 7 ES plans (seeds 3-13 of ``sample_problem``) the defaults succeeded 7/7; noslip 0: 6/7;
    no pad priority: 6/7; neither: 5/7 (failures 11-18 mm off the goal)."""
    elliptic_cone: bool | None = None
    """Force elliptic (True) or pyramidal (False) friction cones; None keeps the model's."""
    pad_priority: bool = True
    """Give the finger pads contact priority (``geom_priority = 1``), so pad-object contacts
    use the pads' parameters (friction 1.2 / 0.02, solref 0.004 s) instead of a mix with the
    object's softer default solref (0.02 s). With the mix a round object in a tilted grasp crept
    16.5 mm along the pads during a 3.5 s carry (noslip did not help); with priority, 3 mm."""
    grip_friction: float | None = None
    """Sliding friction coefficient set on the finger pads and the object's geoms; None keeps
    the model's (pads 1.2, object 1.0)."""
    follow_control: str = "pd"
    """How the arm follows a timed trajectory (``execute_plan(..., trajectory=...)``):
    ``"position"`` sets each actuator's target to the sample's ``q``; ``"pd"`` to
    ``q + (kv / kp) qd``, which turns the position actuator's ``kp (ctrl - q) - kv qdot`` into
    PD tracking of ``q`` and ``qd`` (no lag of ``kv qd / kp`` behind a moving target), and adds
    the feedforward joint torque ``M(q) qdd`` of the sample's acceleration. On 14 plans PD kept
    the arm within 3 mrad of the trajectory, position targets alone within 49 mrad."""
    video_fps: float = 30.0
    """Frames per second of a video (a frame every ``1 / video_fps`` simulated seconds)."""
    video_size: tuple[int, int] = (640, 480)
    """Width and height in pixels of video frames."""

    def __post_init__(self):
        for name in (
            "max_joint_speed",
            "converge_tol",
            "converge_vel",
            "finger_stop_vel",
            "pos_tol",
            "rot_tol",
            "slip_tol",
            "fall_tol",
            "pad_loss_time",
            "lift_radius",
            "video_fps",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(f"ExecConfig.{name} must be a positive number, got {v!r}")
        for name in (
            "converge_timeout",
            "grasp_squeeze",
            "close_time",
            "grip_ramp",
            "grasp_timeout",
            "stop_time",
            "release_time",
            "start_settle",
            "final_settle",
            "contact_tol",
            "table_tolerance",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfig(f"ExecConfig.{name} must be a number >= 0, got {v!r}")
        if self.timestep is not None and not (
            math.isfinite(self.timestep) and 0 < self.timestep <= 0.01
        ):
            raise InvalidConfig(
                f"ExecConfig.timestep must be in (0, 0.01] s, got {self.timestep!r}"
            )
        if self.impratio is not None and not self.impratio >= 1:
            raise InvalidConfig(f"ExecConfig.impratio must be >= 1, got {self.impratio!r}")
        if self.grip_friction is not None and not (
            math.isfinite(self.grip_friction) and self.grip_friction >= 0
        ):
            raise InvalidConfig(
                f"ExecConfig.grip_friction must be >= 0, got {self.grip_friction!r}"
            )
        for name in ("max_joint_accel", "grip_force", "set_down_force"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfig(
                    f"ExecConfig.{name} must be a positive number or None, got {v!r}"
                )
        if self.follow_control not in ("position", "pd"):
            raise InvalidConfig(
                f"ExecConfig.follow_control must be 'position' or 'pd', got {self.follow_control!r}"
            )
        if self.noslip_iterations is not None and not self.noslip_iterations >= 0:
            raise InvalidConfig(
                f"ExecConfig.noslip_iterations must be >= 0, got {self.noslip_iterations!r}"
            )


@dataclass
class ExecResult:
    """Outcome of :func:`execute_plan`."""

    success: bool
    """The object ended within ``pos_tol`` / ``rot_tol`` of the goal (1 cm / 10 deg by default),
    no contact the policy counts ever happened and the object was never dropped."""
    final_pose: np.ndarray
    """The object's pose at the end, shape (7,), ``[x, y, z, qw, qx, qy, qz]``."""
    pos_err: float
    """Distance of ``final_pose`` from the goal position in [m]."""
    rot_err: float
    """Angle of ``final_pose`` from the goal orientation in [rad]."""
    arm_hit_obstacle: bool
    """Some robot geom touched the table or clutter during the run."""
    first_hit_time: float | None
    """Simulated time in [s] of the first such contact, or None."""
    first_hit_geoms: tuple[str, str] | None
    """Names (robot geom, obstacle geom) of the first such contact, or None."""
    object_dropped: bool
    """The object slipped out of the grasp (``slip_tol``) or fell after a release (``fall_tol``)."""
    drop_time: float | None
    """Simulated time in [s] the drop was detected, or None."""
    sim_time: float
    """Simulated time in [s]."""
    wall_time: float
    """Wall-clock time in [s] of the run (rendering included)."""
    reason: str
    """``"success"`` or why the run failed, in words."""
    max_tracking_err: float = 0.0
    """Largest deviation in [rad] of an arm joint from its actuator target during the moves."""
    unconverged_moves: list[int] = field(default_factory=list)
    """Indices of move steps after which the arm did not converge within the timeout."""
    failed_rules: list[str] = field(default_factory=list)
    """The broken success criteria in the order they first happened: contact rules of
    :data:`~mjx_reorient.motion.contacts.RULES` (``"robot-table"``, ``"object-clutter"``,
    ``"robot-object"``, ...), ``"dropped"``, ``"not-at-goal"`` (``"no-solution"`` for a plan
    without steps); empty on success."""
    violations: list[dict] = field(default_factory=list)
    """The first counted contact of each contact rule: ``{"rule", "time" [s], "geom1",
    "geom2", "depth" [m]}`` (``geom1`` is the robot's or the object's geom)."""
    set_down_stops: list[dict] = field(default_factory=list)
    """One ``{"time" [s], "force" [N], "z" [m]}`` per set-down the guard stopped (the table's
    force on the object and the object's height then)."""
    video: str | None = None
    """Path of the video or keyframe folder written, or None."""

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        d = asdict(self)
        d["final_pose"] = [float(v) for v in self.final_pose]
        d["first_hit_geoms"] = list(self.first_hit_geoms) if self.first_hit_geoms else None
        return d
