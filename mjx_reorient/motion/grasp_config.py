"""Settings of the antipodal grasp planner and of the per-pose grasp filter (:class:`GraspConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjx_reorient.errors import InvalidConfig
from mjx_reorient.motion.hand import hand_geometry
from mjx_reorient.world import robot

__all__ = ["SAMPLERS", "OBJECT_CHECKS", "GraspConfig"]

SAMPLERS = ("surface", "hull")
"""Names of the contact samplers of :class:`~.grasps.AntipodalGraspPlanner` (see
:attr:`GraspConfig.sampler`)."""

OBJECT_CHECKS = ("boxes", "mujoco")
"""Names of the hand-vs-object checks of the object-frame grasps (:attr:`GraspConfig.object_check`)."""


@dataclass(frozen=True)
class GraspConfig:
    """Settings of the antipodal grasp planner and of the per-pose grasp filter."""

    sampler: str = "surface"
    """``"surface"``: contact pairs on the true surface, every approach about the contact line
    and every depth of :attr:`finger_depths`, no cap per object (:func:`grasp_sampling.
    surface_candidates`); ``"hull"``: the generator before issue 9 (convex pieces, one depth,
    object-frame NMS and :attr:`max_grasps` applied per object), kept as a baseline."""
    n_surface_samples: int = 1000
    """Surface points sampled (area-weighted) on the object."""
    n_rays: int = 3
    """Rays cast inwards per surface point: along the inward normal, then random directions
    inside the friction cone (these find the grasps across slanted faces, e.g. cones)."""
    balance_rays: bool = True
    """``"surface"`` sampler: after the first rays, cast one more from each contact along the
    bisector of its two normals (the best friction margin across non-parallel faces; adds grasps
    on triangular sections, cones and wedges)."""
    max_seat_tilt: float = float(np.pi)
    """Largest angle [rad] between a grasp's closing line and the bisector of its two contact
    normals for the grasp to count as seated (:mod:`~.grasp_seat`; 0.087 = 5 deg was tried).
    Where it is below ``pi`` the grasp table plans with seated grasps first and with the others
    only where no seated grasp is shared by the poses and reachable
    (:meth:`~.grasp_table.GraspTable.top`). ``pi`` (the default) switches the preference off:
    on novel_dev + novel_dev2 at 5 deg the same 75-76 of 79 valid plans held in physics (one
    tilted grasp was still chosen by the fallback and slipped; BENCHMARKS.md, issue 17 item 5,
    session 8)."""
    mu: float = 1.0
    """Friction coefficient; the friction cone's half angle is ``arctan(mu)``. The scene's objects
    have sliding friction 1.0 and the finger pads 1.2 (MuJoCo uses the larger); the quality
    threshold ``alpha`` keeps a margin inside this cone."""
    n_approach: int = 12
    """Approach directions per contact pair, evenly spaced about the contact line (the whole
    circle; at a pose those from below are dropped, so about half remain: top-down, tilted and
    side approaches)."""
    finger_depths: tuple[float, ...] = (0.005, 0.010, 0.020, 0.035)
    """How far the fingertips reach past the contact line in [m], one grasp per value; each in
    (0, pad length). Shallow ones (5 mm) let the fingers close on a 2 cm slab lying flat without
    touching the table. The ``"hull"`` sampler uses only the first (10 mm in :meth:`legacy`)."""
    shallow_penalty: float = 0.1
    """Fraction of quality lost by the shallowest depth relative to the deepest (linear)."""
    pair_nms_distance: float = 0.004
    """Contact pairs whose midpoints are closer than this [m] and whose lines are within
    :attr:`pair_nms_angle` of a better pair's are dropped before grasp frames are built."""
    pair_nms_angle: float = 0.2
    """Line angle [rad] of the contact-pair suppression above."""
    max_opening: float = robot.MAX_OPENING
    """Largest gap between the finger pads in [m] (the Panda hand: 0.08)."""
    clearance: float = 0.005
    """Extra opening per finger in [m] beyond half the contact width just before closing;
    widest grasp = ``max_opening - 2 * clearance`` (0.07 m, ``SequenceConfig.max_grasp_width``)."""
    approach_opening: float = robot.FINGER_MAX
    """Finger joint value in [m] on the approach (the executor moves with open fingers); at the
    grasp the fingers are checked from this down to half the width plus ``clearance``."""
    min_width: float = 0.004
    """Narrowest accepted object width at the contacts in [m]."""
    alpha: float = 0.5
    """The paper's quality threshold: only grasps with ``h > alpha`` are kept."""
    com_weight: float = 0.3
    """Largest fraction of quality lost for a contact line far from the centre of mass."""
    com_scale: float = 0.05
    """Distance in [m] of the contact line from the centre of mass at which that loss is full."""
    max_grasps: int = 8
    """Most grasps returned per object pose by :func:`grasp_filter.pose_grasps`, applied after
    every filter (hand collision, IK), best first (``"hull"``: per object, before posing)."""
    nms_distance: float = 0.01
    """A grasp within this tcp distance [m] and :attr:`nms_angle` of a better one is not
    returned (per object for ``"hull"``, among the survivors at a pose for ``"surface"``)."""
    nms_angle: float = 0.3
    """Rotation angle [rad] of the non-maximum suppression above."""
    hand_margin: float = 0.005
    """Collision margin in [m] between the hand and the table or clutter; above the IK
    checker's 4 mm robot padding, so a grasp kept here is not rejected again by the IK."""
    object_margin: float = 0.0005
    """Collision margin in [m] between the hand and the grasped object; the object may rise at
    most ``clearance - object_margin`` above a contact within a pad's footprint."""
    pregrasp_distance: float = 0.05
    """Length in [m] of the straight approach, back along the approach axis, that must be free."""
    approach_steps: int = 4
    """Hand poses checked on the approach, from the grasp to the pre-grasp inclusive."""
    object_check: str = "boxes"
    """How the object-frame grasps are checked against the object itself (hand at the grasp,
    fingers opening, straight approach): ``"boxes"``, the hand's boxes swept over those poses
    against the convex collision pieces by separating axes, in numpy, every grasp at once
    (:mod:`~.grasp_clearance`); ``"mujoco"``, pose by pose in MuJoCo C
    (:class:`~.hand.HandChecker`, the check before issue 16, about 10x slower)."""
    min_tcp_height: float = 0.005
    """Posed grasps whose tcp is lower than this above the table top [m] are dropped."""
    max_approach_up: float = 0.1
    """Largest upward component of a posed grasp's approach direction (unit vector; 0 is
    horizontal): grasps come from the upper hemisphere."""
    seed: int = 0
    """Seed of the surface sampling."""
    hold_weight: float = 0.0
    """Exponent of the hold factor (:mod:`~.grasp_hold`: friction margin, contact patch, gravity
    torque about the closing axis at the carry's poses) in the grasp table's ranking
    (:meth:`~.grasp_table.GraspTable.top`: quality x pose factors x hold ** hold_weight).
    0 (the default) switches the hold off: it is not computed and the ranking is the one
    before issue 17. 1 turns it on: on novel_dev it cut slips in the carry (5 -> 2 of 40 valid
    plans) but made the first plan 1.4x slower and lost 2 of 40 problems to the budget, the
    grasps it prefers failing the sequence pre-filter more often (BENCHMARKS.md, issue 17
    item 5)."""
    hold_enough: float = 1.0
    """Grasps whose hold is at least this all rank as holding (factor 1: the ranking before
    among them); below it the rank falls in proportion. 1: every difference in hold counts.
    (0.5 did not bring back the first-plan time on novel_dev's n030_tall: 7.95 s vs 4.03 s
    off, where 1.0 gave 4.7-5.3 s.)"""
    hold_keep: float = 0.5
    """Of the grasps the grasp table selects for a carry, those whose hold is below this
    fraction of the best one's are dropped (the solvers try every selected grasp, the anytime
    solver keeps the cheapest plan, whichever grasp it holds by); 0 keeps them all."""
    hold_patch_weight: float = 0.5
    """Largest fraction of the hold lost by a contact with no flat surface under the pad."""
    hold_flat_tol: float = 0.001
    """Surface within this distance [m] of a contact's tangent plane counts as under the pad."""
    hold_torque: float = 0.05
    """Gravity torque about the closing axis [N m] at which the hold's torque factor is 1/2.
    The pads' torsional friction (``condim 4``, 0.02 m x about 10 N of grip) would resist
    0.4 N m, but MuJoCo's soft contacts creep under a sustained torque: on novel_dev a 0.3 kg
    bottle held 28 mm from its centre of mass (0.08 N m) turned about 20 deg in the pads as it
    left the table, enough to set it down 23 mm off the goal."""

    @staticmethod
    def legacy(**overrides) -> GraspConfig:
        """The generator before issue 9: ``"hull"`` sampler, 8 approaches, one 10 mm depth,
        200 grasps per object chosen by quality before any per-pose filter."""
        base = dict(
            sampler="hull", n_approach=8, finger_depths=(0.010,), max_grasps=200, balance_rays=False
        )
        base.update(overrides)
        return GraspConfig(**base)

    def __post_init__(self):
        if self.object_check not in OBJECT_CHECKS:
            raise InvalidConfig(
                f"GraspConfig.object_check: {self.object_check!r} is unknown; "
                f"valid: {list(OBJECT_CHECKS)}"
            )
        if self.sampler not in SAMPLERS:
            raise InvalidConfig(
                f"GraspConfig.sampler: {self.sampler!r} is unknown; valid: {list(SAMPLERS)}"
            )
        ints = {
            "n_surface_samples": 1,
            "n_rays": 1,
            "n_approach": 1,
            "max_grasps": 1,
            "approach_steps": 1,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if int(v) != v or v < lo:
                raise InvalidConfig(f"GraspConfig.{name} must be an integer >= {lo}, got {v}")
        pos = ("mu", "max_opening", "com_scale", "nms_angle", "pair_nms_angle")
        for name in pos:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a positive number, got {v}")
        nonneg = (
            "clearance",
            "min_width",
            "nms_distance",
            "pair_nms_distance",
            "hand_margin",
            "object_margin",
            "pregrasp_distance",
            "min_tcp_height",
        )
        for name in nonneg:
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a number >= 0, got {v}")
        depths = np.asarray(self.finger_depths, dtype=float).reshape(-1)
        pad = hand_geometry().pad_length
        if depths.size == 0 or not np.all((depths > 0) & (depths < pad)):
            raise InvalidConfig(
                f"GraspConfig.finger_depths must be numbers in (0, {pad:.3f}) m, "
                f"got {self.finger_depths!r}"
            )
        if not 0.0 <= self.max_seat_tilt <= np.pi:
            raise InvalidConfig(
                f"GraspConfig.max_seat_tilt must be in [0, pi] rad, got {self.max_seat_tilt}"
            )
        if not 0.0 <= self.alpha < 1.0:
            raise InvalidConfig(f"GraspConfig.alpha must be in [0, 1), got {self.alpha}")
        if not 0.0 <= self.com_weight < 1.0:
            raise InvalidConfig(f"GraspConfig.com_weight must be in [0, 1), got {self.com_weight}")
        if not (np.isfinite(self.hold_weight) and self.hold_weight >= 0):
            raise InvalidConfig(f"GraspConfig.hold_weight must be >= 0, got {self.hold_weight}")
        if not 0.0 < self.hold_enough <= 1.0:
            raise InvalidConfig(
                f"GraspConfig.hold_enough must be in (0, 1], got {self.hold_enough}"
            )
        if not 0.0 <= self.hold_keep <= 1.0:
            raise InvalidConfig(f"GraspConfig.hold_keep must be in [0, 1], got {self.hold_keep}")
        if not 0.0 <= self.hold_patch_weight < 1.0:
            raise InvalidConfig(
                f"GraspConfig.hold_patch_weight must be in [0, 1), got {self.hold_patch_weight}"
            )
        for name in ("hold_flat_tol", "hold_torque"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InvalidConfig(f"GraspConfig.{name} must be a positive number, got {v}")
        if not 0.0 <= self.shallow_penalty < 1.0:
            raise InvalidConfig(
                f"GraspConfig.shallow_penalty must be in [0, 1), got {self.shallow_penalty}"
            )
        if not -1.0 <= self.max_approach_up <= 1.0:
            raise InvalidConfig(
                f"GraspConfig.max_approach_up must be in [-1, 1], got {self.max_approach_up}"
            )
        if self.max_opening > robot.MAX_OPENING + 1e-12:
            raise InvalidConfig(
                f"GraspConfig.max_opening {self.max_opening} exceeds the hand's {robot.MAX_OPENING} m"
            )
        if self.max_width <= self.min_width:
            raise InvalidConfig(
                f"GraspConfig: max_opening - 2 * clearance = {self.max_width:.4f} m leaves no "
                f"widths above min_width = {self.min_width} m"
            )
        if self.clearance <= self.object_margin:
            raise InvalidConfig(
                f"GraspConfig.clearance ({self.clearance}) must exceed object_margin "
                f"({self.object_margin}), or every grasp touches the object"
            )
        if not 0 < self.approach_opening <= robot.FINGER_MAX:
            raise InvalidConfig(
                f"GraspConfig.approach_opening must be in (0, {robot.FINGER_MAX}], "
                f"got {self.approach_opening}"
            )

    @property
    def max_width(self) -> float:
        """Widest accepted object width at the contacts in [m]."""
        return self.max_opening - 2.0 * self.clearance

    @property
    def cone_half_angle(self) -> float:
        """Half angle of the friction cone in [rad]."""
        return float(np.arctan(self.mu))
