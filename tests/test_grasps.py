"""Tests of mjx_reorient.motion.grasps: antipodal geometry, posed filtering, transfer, determinism."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import trimesh

from mjx_reorient.errors import InvalidConfig, InvalidPose
from mjx_reorient.geometry import invert, matrix_to_pose, pose_to_matrix
from mjx_reorient.motion import grasp_filter, grasp_set, grasps
from mjx_reorient.motion import hand as handlib
from mjx_reorient.world import library, objects, placements, robot
from mjx_reorient.world.problem import Clutter, Problem, Table

CFG = grasps.GraspConfig()


def _resting_pose(obj, k: int = 0, yaw: float = 0.3, xy=(0.5, 0.1)) -> np.ndarray:
    sp = placements.stable_placements(obj, table_height=0.0)
    c, s = np.cos(yaw), np.sin(yaw)
    t = np.eye(4)
    t[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ sp.rotations[k]
    t[:3, 3] = [xy[0], xy[1], sp.heights[k]]
    return matrix_to_pose(t)


def _problem(obj, pose) -> Problem:
    return Problem(obj=obj, start_pose=pose, goal_pose=pose, table=Table())


def _face_normals_at(obj, points):
    surface = obj.mesh  # the true surface
    closest, dist, tri = trimesh.proximity.closest_point(surface, points)
    return np.asarray(surface.face_normals)[tri], dist


@pytest.mark.parametrize("name", ["box_04", "cylinder_00"])
def test_object_grasps_are_antipodal(name):
    obj = library.load_library_object(name)
    gs = grasps.AntipodalGraspPlanner().object_grasps(obj)
    assert len(gs) > 20
    g = len(gs)
    assert gs.tcp.shape == (g, 4, 4) and gs.contacts.shape == (g, 2, 3)
    assert np.all(gs.width <= robot.MAX_OPENING) and np.all(gs.width <= CFG.max_width + 1e-12)
    assert np.all(gs.quality > CFG.alpha) and np.all(gs.quality <= 1.0)
    assert np.all(np.diff(gs.quality) <= 1e-12)  # sorted, best first
    c1, c2 = gs.contacts[:, 0], gs.contacts[:, 1]
    line = c2 - c1
    assert np.allclose(np.linalg.norm(line, axis=1), gs.width)
    line /= np.linalg.norm(line, axis=1, keepdims=True)
    # Both contacts lie on the surface; both normals are inside the friction cone of the line.
    n1, d1 = _face_normals_at(obj, c1)
    n2, d2 = _face_normals_at(obj, c2)
    assert d1.max() < 1e-6 and d2.max() < 1e-6
    theta = np.arctan(CFG.mu)
    assert np.all(np.einsum("ij,ij->i", line, -n1) >= np.cos(theta) - 1e-9)
    assert np.all(np.einsum("ij,ij->i", line, n2) >= np.cos(theta) - 1e-9)
    # Frames: rigid, hand y along the contact line, the tcp on the approach axis through the
    # line's midpoint, the fingertips one of the configured depths past the line.
    r = gs.tcp[:, :3, :3]
    assert np.allclose(np.einsum("nji,njk->nik", r, r), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(r), 1.0)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", r[:, :, 1], line)), 1.0)
    off = gs.tcp[:, :3, 3] - 0.5 * (c1 + c2)
    along = np.einsum("ij,ij->i", off, r[:, :, 2])
    assert np.allclose(off, along[:, None] * r[:, :, 2], atol=1e-9)
    depth = along + handlib.hand_geometry().tip_reach
    assert np.all(np.min(np.abs(depth[:, None] - np.asarray(CFG.finger_depths)), axis=1) < 1e-9)
    assert len(set(np.round(depth, 6))) == len(CFG.finger_depths)


def test_fingers_cover_the_contacts():
    """Each contact lies on a pad's inner face, inside its footprint (independent of the planner)."""
    hand = handlib.hand_geometry()
    obj = library.load_library_object("mug_00")
    gs = grasps.AntipodalGraspPlanner().object_grasps(obj)
    assert len(gs) > 0
    local = np.einsum("nji,nkj->nki", gs.tcp[:, :3, :3], gs.contacts - gs.tcp[:, None, :3, 3])
    assert np.allclose(np.abs(local[..., 1]), gs.width[:, None] / 2, atol=1e-9)
    assert np.all(np.abs(local[..., 0]) <= hand.pad_half_width)
    tip = hand.tip_reach
    assert np.all(local[..., 2] <= tip) and np.all(local[..., 2] >= tip - hand.pad_length)


def _independent_hand_model(problem: Problem, obj, pose):
    """Hand of panda.xml (parsed with ElementTree) on a free joint, plus table, clutter, object.

    Clutter pieces become convex mesh geoms from :meth:`Clutter.hull_vertices`, so nothing here
    shares code with the planner's checker.
    """
    root = ET.parse(robot.PANDA_XML).getroot()
    hand = next(b for b in root.iter("body") if b.get("name") == "hand")
    hand.attrib.pop("pos", None)
    hand.attrib.pop("quat", None)
    hand.insert(0, ET.Element("freejoint", name="hand_free"))
    xml = ET.Element("mujoco")
    xml.append(root.find("compiler"))
    xml.append(root.find("default"))
    wb = ET.SubElement(xml, "worldbody")
    wb.append(hand)
    spec = mujoco.MjSpec.from_string(ET.tostring(xml, encoding="unicode"))
    t = problem.table
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[t.half_size[0], t.half_size[1], t.thickness / 2],
        pos=[t.center[0], t.center[1], t.height - t.thickness / 2],
    )
    for i, c in enumerate(problem.clutter):
        for k, verts in enumerate(c.hull_vertices()):
            mesh = spec.add_mesh(name=f"clutter{i}_{k}")
            mesh.uservert = np.asarray(verts, float).reshape(-1).tolist()
            spec.worldbody.add_geom(
                name=f"clutter{i}_{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name
            )
    objects.add_object_to_spec(spec, obj, "obj", pose, free=False, visual=False)
    return spec.compile()


def _assert_hand_free(problem: Problem, obj, pose, posed) -> None:
    """Put the hand at every posed grasp (fingers at width / 2 + clearance) and look for contact."""
    m = _independent_hand_model(problem, obj, pose)
    d = mujoco.MjData(m)
    site = m.site("tcp").id
    fingers = [m.joint(n).qposadr[0] for n in robot.FINGER_JOINTS]
    hand_bodies = {m.body(n).id for n in ("hand", "left_finger", "right_finger")}
    hand_boxes = [
        g for g in range(m.ngeom) if m.geom_group[g] == 3 and m.geom_bodyid[g] in hand_bodies
    ]
    assert len(hand_boxes) == 3
    for i in range(len(posed)):
        d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
        d.qpos[fingers] = posed.width[i] / 2 + CFG.clearance
        mujoco.mj_kinematics(m, d)
        t_site = np.eye(4)
        t_site[:3, :3], t_site[:3, 3] = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
        hand_pose = posed.tcp[i] @ invert(t_site)  # hand frame = free body frame at qpos 0
        d.qpos[:7] = matrix_to_pose(hand_pose)
        mujoco.mj_forward(m, d)
        assert np.allclose(d.site_xpos[site], posed.tcp[i][:3, 3], atol=1e-9)
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            hand_pair = (g1 in hand_boxes) != (g2 in hand_boxes)
            assert not (hand_pair and c.dist < 0), (
                f"grasp {i}: hand penetrates {m.geom(g2 if g1 in hand_boxes else g1).name}"
            )
        # Geometric check without MuJoCo's collision: every box corner of the hand above the table.
        for g in hand_boxes:
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            world = (corners * m.geom_size[g]) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            assert world[:, 2].min() >= problem.table.height - 1e-9


def test_posed_grasps_never_touch_table_or_object():
    obj = library.load_library_object("box_04")
    pose = _resting_pose(obj)
    problem = _problem(obj, pose)
    gs = grasps.AntipodalGraspPlanner().object_grasps(obj)
    posed = grasps.posed_grasps(problem, obj, pose, gs)
    assert 0 < len(posed) < len(gs)  # some grasps (e.g. from below) must go
    assert np.allclose(posed.tcp, pose_to_matrix(pose) @ gs.tcp[posed.index])
    assert np.all(np.diff(posed.quality) <= 1e-12)
    _assert_hand_free(problem, obj, pose, posed)


def test_posed_grasps_avoid_clutter():
    obj = library.load_library_object("box_05")  # a 4.3 cm cube
    pose = _resting_pose(obj, yaw=0.0)
    wall = Clutter(
        pose=np.array([pose[0] + 0.045, pose[1], 0.06, 1, 0, 0, 0]), half_size=(0.01, 0.08, 0.06)
    )
    bare = _problem(obj, pose)
    cluttered = dataclasses.replace(bare, clutter=(wall,))
    gs = grasps.object_grasps(obj)
    free = grasps.posed_grasps(bare, obj, pose, gs)
    near_wall = grasps.posed_grasps(cluttered, obj, pose, gs)
    assert 0 < len(near_wall) < len(free)
    assert set(near_wall.index) <= set(free.index)
    _assert_hand_free(cluttered, obj, pose, near_wall)
    # A scene gives the same answer as its problem.
    from mjx_reorient.world.scene import Scene

    via_scene = grasps.posed_grasps(Scene(cluttered), None, pose, gs)
    assert np.array_equal(via_scene.index, near_wall.index)


def test_flat_box_has_grasps_from_above():
    obj = library.load_library_object("box_04")  # 0.142 x 0.065 x 0.022 m
    sp = placements.stable_placements(obj)
    flat = int(np.argmax(np.abs(sp.rotations[:, 2, 2])))  # object z (thinnest) vertical
    pose = _resting_pose(obj, k=flat)
    posed = grasps.posed_grasps(_problem(obj, pose), obj, pose, grasps.object_grasps(obj))
    assert len(posed) > 0
    down = posed.approach[:, 2] < -0.95
    assert np.any(down)
    assert np.all(posed.tcp[:, 2, 3] >= CFG.min_tcp_height)


def test_transfer_is_consistent():
    rng = np.random.default_rng(4)
    obj = library.load_library_object("cylinder_00")
    gs = grasps.object_grasps(obj)
    for _ in range(5):
        qa, qb = rng.normal(size=4), rng.normal(size=4)
        pi = np.concatenate([rng.uniform(-1, 1, 3), qa / np.linalg.norm(qa)])
        pj = np.concatenate([rng.uniform(-1, 1, 3), qb / np.linalg.norm(qb)])
        gi = pose_to_matrix(pi) @ gs.tcp
        gj = grasp_set.transfer(gi, pi, pj)
        assert np.allclose(gj, pose_to_matrix(pj) @ gs.tcp, atol=1e-9)
        assert np.allclose(grasp_set.transfer(gj, pj, pi), gi, atol=1e-9)
        # The grasp relative to the object is unchanged.
        assert np.allclose(invert(pose_to_matrix(pj)) @ gj, gs.tcp, atol=1e-9)


def test_deterministic_and_cached():
    obj = library.load_library_object("lshape_00")
    cfg = grasps.GraspConfig(seed=3, n_surface_samples=300)
    a = grasps.AntipodalGraspPlanner(cfg)._compute(obj)
    b = grasps.AntipodalGraspPlanner(cfg)._compute(obj)
    assert len(a) > 0
    assert np.array_equal(a.tcp, b.tcp) and np.array_equal(a.quality, b.quality)
    c = grasps.AntipodalGraspPlanner(dataclasses.replace(cfg, seed=4))._compute(obj)
    assert not (a.tcp.shape == c.tcp.shape and np.allclose(a.tcp, c.tcp))
    planner = grasps.AntipodalGraspPlanner(cfg)
    assert planner.object_grasps(obj) is planner.object_grasps(obj)
    # The pre-issue-9 generator caps per object.
    legacy = grasps.AntipodalGraspPlanner(grasps.GraspConfig.legacy(max_grasps=50))
    assert 0 < len(legacy.object_grasps(obj)) <= 50


def test_nms_keeps_grasps_apart():
    obj = library.load_library_object("box_05")
    gs = grasps.object_grasps(obj, grasps.GraspConfig.legacy())
    pos, rot = gs.tcp[:, :3, 3], gs.tcp[:, :3, :3]
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    cos = (np.einsum("aij,bij->ab", rot, rot) - 1) / 2
    close = (dist < CFG.nms_distance) & (cos > np.cos(CFG.nms_angle))
    np.fill_diagonal(close, False)
    assert not close.any()


def test_interface_and_bad_input():
    with pytest.raises(TypeError):
        grasps.GraspPlanner()
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(mu=-1.0)
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(clearance=0.05)
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(n_approach=0)
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(alpha=1.5)
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(finger_depths=(0.0,))
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(finger_depths=(0.01, 0.2))
    with pytest.raises(InvalidConfig):
        grasps.GraspConfig(sampler="graspnet")
    with pytest.raises(InvalidConfig):
        grasps.AntipodalGraspPlanner().object_grasps("box_04")
    obj = library.load_library_object("box_05")
    problem = _problem(obj, _resting_pose(obj))
    with pytest.raises(InvalidPose):
        grasps.posed_grasps(problem, obj, [0, 0, 0, 2, 0, 0, 0], grasps.object_grasps(obj))
    with pytest.raises(InvalidConfig):
        grasps.posed_grasps("scene", obj, problem.start_pose, grasps.object_grasps(obj))


# ---------------------------------------------------------------------------------------------
# Per-pose grasps (grasp_filter.pose_grasps)


def _placement(obj, pick: str) -> int:
    """A stable placement of ``obj``: "axis_horizontal" (object z level), "flat" (object z
    vertical) or "likely" (the most probable)."""
    sp = placements.stable_placements(obj)
    zz = np.abs(sp.rotations[:, 2, 2])
    if pick == "axis_horizontal":
        return int(np.argmin(zz))
    if pick == "flat":
        return int(np.argmax(zz))
    return 0


def _slab(tmp_path_factory):
    path = tmp_path_factory.mktemp("slab") / "slab.stl"
    trimesh.creation.box(extents=(0.10, 0.06, 0.02)).export(path)
    return objects.load_mesh_object(path)


@pytest.fixture(scope="module")
def hard_shapes(tmp_path_factory):
    """Shapes whose grasps before issue 9 were never free at some pose: a 2 cm slab lying flat,
    a bottle and a cone on their sides, a mug (upright and on its side)."""
    return [
        (_slab(tmp_path_factory), "flat"),
        (library.load_library_object("bottle_02"), "axis_horizontal"),
        (library.load_library_object("cone_00"), "axis_horizontal"),
        (library.load_library_object("mug_00"), "likely"),
        (library.load_library_object("mug_00"), "axis_horizontal"),
    ]


def test_coverage_of_hard_shapes(hard_shapes):
    for obj, pick in hard_shapes:
        pose = _resting_pose(obj, k=_placement(obj, pick), yaw=0.7)
        problem = _problem(obj, pose)
        got = grasp_filter.pose_grasps(problem, obj, pose)
        assert len(got) > 0, f"{obj.name} ({pick}): no usable grasp"
        assert len(got) <= CFG.max_grasps
        assert np.all(got.width <= 0.07 + 1e-12)
        assert np.all(got.approach[:, 2] <= CFG.max_approach_up + 1e-9)
        assert np.all(np.diff(got.quality) <= 1e-12)
        g = grasps.object_grasps(obj)
        assert np.allclose(got.tcp, pose_to_matrix(pose) @ g.tcp[got.index], atol=1e-12)
        # Independent checks: the hand at each grasp touches nothing, and the arm reaches it.
        _assert_hand_free(problem, obj, pose, got)
        from mjx_reorient.motion.collision import CollisionChecker
        from mjx_reorient.motion.ik import solve_ik
        from mjx_reorient.world.scene import Scene

        checker = CollisionChecker(Scene(problem))
        checker.release(object_pose=pose, finger_opening=robot.MAX_OPENING)
        for t in got.tcp[:2]:
            assert solve_ik(Scene(problem), t, validity_fn=checker.is_valid).success


def test_slab_gets_shallow_grasps_from_above(hard_shapes):
    """The 2 cm slab lying flat: its free grasps close across it from above, with fingertips
    that stop short of the table; a grasp reaching 35 mm past its contacts is never free."""
    obj, pick = hard_shapes[0]
    pose = _resting_pose(obj, k=_placement(obj, pick))
    pf = grasp_filter.PoseFilter(_problem(obj, pose))
    mask, _ = pf.free(pose)
    world = pf.world(pose)[mask]
    assert mask.sum() > 0 and np.all(world[:, 2, 2] <= -0.5 + 1e-9)  # top-down or tilted
    mid = pf.grasps.contacts[mask].mean(axis=1)  # object frame
    depth = np.einsum(
        "nk,nk->n", pf.grasps.tcp[mask][:, :3, 3] - mid, pf.grasps.tcp[mask][:, :3, 2]
    )
    depth += handlib.hand_geometry().tip_reach
    assert np.any(np.isclose(depth, 0.005)) and not np.any(np.isclose(depth, 0.035))


def test_free_mask_matches_the_hand_checker():
    """The numpy table test and clutter boxes give exactly the MuJoCo answer on every grasp."""
    obj = library.load_library_object("box_05")
    pose = _resting_pose(obj, yaw=0.0)
    wall = Clutter(
        pose=np.array([pose[0] + 0.05, pose[1], 0.06, 1, 0, 0, 0]), half_size=(0.01, 0.08, 0.06)
    )
    problem = dataclasses.replace(_problem(obj, pose), clutter=(wall,))
    cfg = grasps.GraspConfig(n_surface_samples=300)
    pf = grasp_filter.PoseFilter(problem, config=cfg)
    mask, quality = pf.free(pose)
    world = pf.world(pose)
    ref = (world[:, 2, 2] <= cfg.max_approach_up) & (world[:, 2, 3] >= cfg.min_tcp_height)
    hc = handlib.HandChecker(obj, problem, cfg.hand_margin, cfg.object_margin)
    hc.set_object_pose(pose)
    rows = np.flatnonzero(ref)
    ref[rows] = hc.approach_free(
        world[rows],
        pf.grasps.width[rows] / 2 + cfg.clearance,
        cfg.approach_opening,
        cfg.pregrasp_distance,
        cfg.approach_steps,
    )
    assert mask.sum() > 0 and np.array_equal(mask, ref)
    assert np.all(quality <= pf.grasps.quality + 1e-12)


def test_pose_grasps_same_seed_same_grasps():
    obj = library.load_library_object("cylinder_00")
    pose = _resting_pose(obj, k=_placement(obj, "axis_horizontal"))
    cfg = grasps.GraspConfig(seed=7, n_surface_samples=300)

    def fresh():
        grasps._OBJECT_CACHE.clear()
        grasp_filter._FILTERS.clear()
        return grasp_filter.pose_grasps(_problem(obj, pose), obj, pose, cfg)

    a, b = fresh(), fresh()
    assert len(a) > 0
    for f in ("tcp", "width", "quality", "index"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    c = grasp_filter.pose_grasps(_problem(obj, pose), obj, pose, dataclasses.replace(cfg, seed=8))
    assert not (a.tcp.shape == c.tcp.shape and np.allclose(a.tcp, c.tcp))


class _OneGrasp(grasps.GraspPlanner):
    """A stand-in for a learned planner: one given grasp (object frame)."""

    def __init__(self, tcp, width):
        self.tcp, self.width = tcp, width

    def object_grasps(self, obj):
        contacts = (self.tcp[:3, :3] @ np.array([[0, -1, 0], [0, 1, 0]]).T).T * self.width / 2
        contacts = contacts + self.tcp[:3, 3]
        return grasps.GraspSet(
            self.tcp[None], np.array([self.width]), np.ones(1), contacts[None], np.zeros(1, int)
        )


def test_a_planner_plugs_into_pose_grasps():
    obj = library.load_library_object("box_05")
    pose = _resting_pose(obj, yaw=0.0)
    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down, closing along world y
    down[:3, 3] = pose[:3]
    width = float(np.ptp(obj.hull_vertices @ pose_to_matrix(pose)[:3, :3].T, axis=0)[1])
    planner = _OneGrasp(invert(pose_to_matrix(pose)) @ down, width)
    got = grasp_filter.pose_grasps(_problem(obj, pose), obj, pose, planner=planner)
    assert len(got) == 1 and got.index[0] == 0
    assert np.allclose(got.tcp[0], down)
    # The same grasp approached from below is dropped.
    up = down.copy()
    up[:3, :3] = np.diag([1.0, 1.0, 1.0])
    planner = _OneGrasp(invert(pose_to_matrix(pose)) @ up, width)
    assert len(grasp_filter.pose_grasps(_problem(obj, pose), obj, pose, planner=planner)) == 0
    with pytest.raises(InvalidConfig):
        grasp_filter.pose_grasps(_problem(obj, pose), obj, pose, planner="graspnet")
    with pytest.raises(InvalidConfig):
        grasp_filter.pose_grasps("scene", obj, pose)


def test_graspable_sampler_resamples_until_both_poses_have_a_grasp():
    from mjx_reorient.errors import InvalidProblem
    from mjx_reorient.motion import problems
    from mjx_reorient.world.problem import sample_problem

    raw = sample_problem(1)  # cylinder_02: no usable grasp at its goal
    assert not problems.graspable(raw)
    p = problems.sample_graspable_problem(1)
    again = problems.sample_graspable_problem(1)
    assert p.object_source != raw.object_source or not np.allclose(p.goal_pose, raw.goal_pose)
    assert np.array_equal(p.start_pose, again.start_pose)
    assert np.array_equal(p.goal_pose, again.goal_pose)
    assert problems.graspable(p)
    free = problems.sample_graspable_problem(1, problems.GraspableConfig(restricted=False))
    assert np.array_equal(free.goal_pose, raw.goal_pose)
    with pytest.raises(InvalidConfig):
        problems.sample_graspable_problem(-1)
    with pytest.raises(InvalidProblem):  # one try only, and that problem has no usable grasp
        problems.sample_graspable_problem(
            1, problems.GraspableConfig(max_tries=1), object_name="cylinder_02"
        )


def test_balanced_rays_find_grasps_across_a_triangular_section():
    """Faces 120 deg apart: random directions in the cone rarely give a line 30 deg off both
    normals; the bisector ray does, and its grasps stay antipodal."""
    obj = library.load_library_object("prism_03")  # a triangular prism
    plain = grasps.GraspConfig(n_surface_samples=400, balance_rays=False)
    balanced = dataclasses.replace(plain, balance_rays=True)
    a = grasps.AntipodalGraspPlanner(plain)._compute(obj)
    b = grasps.AntipodalGraspPlanner(balanced)._compute(obj)
    assert len(b) > max(10, 3 * len(a))
    line = b.contacts[:, 1] - b.contacts[:, 0]
    line /= np.linalg.norm(line, axis=1, keepdims=True)
    n1, d1 = _face_normals_at(obj, b.contacts[:, 0])
    n2, d2 = _face_normals_at(obj, b.contacts[:, 1])
    assert d1.max() < 1e-6 and d2.max() < 1e-6
    cos = np.cos(np.arctan(plain.mu)) - 1e-9
    assert np.all(np.einsum("ij,ij->i", line, -n1) >= cos)
    assert np.all(np.einsum("ij,ij->i", line, n2) >= cos)


def test_object_grasps_disk_cache(tmp_path, monkeypatch):
    """A new process reads an object's grasps from disk; a corrupt entry is searched again."""
    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path))
    obj = library.load_library_object("box_02")
    cfg = grasps.GraspConfig(seed=7)
    grasps._OBJECT_CACHE.clear()
    first = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
    (entry,) = (tmp_path / "grasps").glob("*.npz")
    grasps._OBJECT_CACHE.clear()  # as in a new process
    again = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
    for field in ("tcp", "width", "quality", "contacts", "index"):
        np.testing.assert_array_equal(getattr(first, field), getattr(again, field))
    entry.write_bytes(b"not an npz")
    grasps._OBJECT_CACHE.clear()
    redone = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
    np.testing.assert_array_equal(first.tcp, redone.tcp)
    assert entry.stat().st_size > 100  # rewritten
    monkeypatch.setenv("MJX_REORIENT_CACHE", "off")
    grasps._OBJECT_CACHE.clear()
    assert len(grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)) == len(first)
