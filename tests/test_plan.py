"""Plan files and the kinematic plan checker, on a real pick-and-place plan of a box.

The plan is built by ``tests/plan_builders.py`` (a small damped-least-squares IK on the scene:
approach from above, straight down, grasp, lift, carry to a goal a few cm away, set down, release,
retreat), which the execution, trajectory, render, view and CLI tests share.
"""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plan_builders import (
    box_problem,
    early_release_steps,
    into_table_steps,
    make_plan,
    pick_place_parts,
    pick_place_steps,
    two_stage_steps,
)

from mjx_reorient.errors import InvalidPlan
from mjx_reorient.motion.check import CheckConfig, check_plan
from mjx_reorient.motion.plan import (
    Plan,
    Step,
    load_plan,
    load_plan_scene,
    plan_paths,
    save_plan,
)
from mjx_reorient.world import robot
from mjx_reorient.world.problem import Clutter, Problem, save_problem
from mjx_reorient.world.scene import write_scene_xml
from mjx_reorient.world.scene_match import scene_mismatch

# ---------------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope="module")
def problem() -> Problem:
    return box_problem()


@pytest.fixture(scope="module")
def parts(problem) -> dict:
    return pick_place_parts(problem)


@pytest.fixture(scope="module")
def plan(problem, parts) -> Plan:
    return make_plan(problem, pick_place_steps(parts))


def _errors(plan, problem, **kw) -> list[str]:
    report = check_plan(plan, problem, CheckConfig(**kw))
    assert report.ok == (not report.errors)
    return report.errors


def _replace(steps: list[Step], i: int, step: Step) -> list[Step]:
    out = list(steps)
    out[i] = step
    return out


# ---------------------------------------------------------------------------------------------
# check_plan


def test_valid_plan_passes(plan, problem):
    report = check_plan(plan, problem)
    assert report.ok, report.errors
    s = report.stats
    assert s["n_releases"] == 1 and s["n_moves"] == 4
    assert s["final_pos_err"] < 1e-3 and s["final_rot_err"] < 1e-2
    assert s["move_cost"] == pytest.approx(plan.cost)
    # Dense checking: at least one configuration per 0.01 rad of joint path.
    assert s["n_configs_checked"] >= s["joint_path_rad"] / 0.01
    report.raise_if_invalid()


def test_move_not_starting_where_previous_ended(plan, problem):
    q = plan.steps[1].q.copy()
    q[0, 0] += 0.01
    bad = make_plan(problem, _replace(list(plan.steps), 1, Step.move(q)))
    errs = _errors(bad, problem)
    assert any(
        e.startswith("step 1 (move)") and "does not start where" in e and "joint1" in e
        for e in errs
    ), errs


def test_first_move_must_start_at_robot_q(plan, problem):
    q = plan.steps[0].q.copy()
    q[0, 3] -= 0.02
    errs = _errors(make_plan(problem, _replace(list(plan.steps), 0, Step.move(q))), problem)
    assert any("step 0 (move): waypoint 0 does not start" in e for e in errs), errs


def test_waypoint_jump(plan, problem):
    q = plan.steps[0].q
    assert len(q) > 4
    k = len(q) // 2
    gapped = np.delete(q, k, axis=0)
    assert np.linalg.norm(gapped[k] - gapped[k - 1]) > 0.05
    errs = _errors(make_plan(problem, _replace(list(plan.steps), 0, Step.move(gapped))), problem)
    assert any(f"step 0 (move): waypoints {k - 1} and {k} are" in e for e in errs), errs


def test_joint_limits(plan, problem):
    q = plan.steps[5].q.copy()
    q[-1, 6] = robot.JOINT_UPPER[6] + 0.01
    steps = _replace(list(plan.steps), 5, Step.move(q))
    errs = _errors(make_plan(problem, steps), problem, max_waypoint_step=10.0)
    assert any(
        f"step 5 (move): waypoint {len(q) - 1} has joint7" in e and "outside its limits" in e
        for e in errs
    ), errs


def test_path_through_table(parts, problem):
    bad = make_plan(problem, into_table_steps(parts))
    errs = _errors(bad, problem)
    hit = [e for e in errs if e.startswith("step 6 (move)") and "robot touches an obstacle" in e]
    assert hit and "the table" in hit[0] and "waypoint" in hit[0], errs
    # Only the added move is at fault.
    assert all(e.startswith("step 6") for e in errs), errs


def test_grasp_with_fingers_3cm_away(problem):
    # The tcp stops 3 cm + half the box + the 1 cm tcp-to-fingertip offset above the box centre:
    # the fingertips hang 3 cm over the box's top face.
    h = float(np.ptp(problem.obj.support[:, 2]))
    parts = pick_place_parts(problem, grasp_dz=0.03 + h / 2 + 0.01)
    errs = _errors(make_plan(problem, pick_place_steps(parts)), problem)
    grasp = [e for e in errs if e.startswith("step 2 (grasp)")]
    assert grasp, errs
    mm = [float(e.split(" is ")[1].split(" mm")[0]) for e in grasp if "finger is" in e]
    assert mm and all(25.0 < v < 35.0 for v in mm), grasp


def test_grasp_width_too_small_penetrates(parts, problem):
    steps = _replace(pick_place_steps(parts), 2, Step.grasp(parts["width"] - 0.03))
    errs = _errors(make_plan(problem, steps), problem)
    assert any(e.startswith("step 2 (grasp)") and "penetrates the object" in e for e in errs), errs


def test_grasp_width_out_of_range(parts, problem):
    steps = _replace(pick_place_steps(parts), 2, Step.grasp(0.09))
    errs = _errors(make_plan(problem, steps), problem)
    assert any("step 2 (grasp): width 0.0900 m outside [0, 0.08] m" in e for e in errs), errs


def test_release_in_mid_air(parts, problem):
    errs = _errors(make_plan(problem, early_release_steps(parts)), problem)
    assert any(e.startswith("step 4 (release 0)") and "floating" in e for e in errs), errs
    assert any("from the goal pose" in e for e in errs), errs


def test_holding_flag_must_match(parts, problem):
    steps = pick_place_steps(parts)
    steps[5] = Step.move(steps[5].q, holding=True)
    errs = _errors(make_plan(problem, steps), problem)
    assert any("step 5 (move" in e and "says holding=true" in e for e in errs), errs


def test_robot_must_not_touch_resting_object(parts, problem):
    # After the release, sweep the open hand along x through the box standing at the goal: the
    # fingers close along x, so a finger pad runs into it.
    ik, rot = parts["ik"], parts["rot"]
    g = problem.goal_pose[:3]
    to_start = ik.line(g + [0.0, 0.0, 0.10], g + [-0.12, 0.0, 0.10], rot, parts["retreat"][-1])
    down = ik.line(g + [-0.12, 0.0, 0.10], g + [-0.12, 0.0, 0.0], rot, to_start[-1])
    sweep = ik.line(g + [-0.12, 0.0, 0.0], g + [0.12, 0.0, 0.0], rot, down[-1])
    steps = pick_place_steps(parts) + [Step.move(to_start), Step.move(down), Step.move(sweep)]
    errs = _errors(make_plan(problem, steps), problem)
    assert errs and all(e.startswith("step 8 (move)") for e in errs), errs
    assert any("robot touches the object" in e and "finger" in e for e in errs), errs


def test_dragging_object_along_table(problem):
    # Carry 2 mm below the resting height (inside the 3 mm touch depth) the whole way: touching
    # the table more than 2 cm from both the pick and the place spots is an error.
    parts = pick_place_parts(problem, lift=0.10, carry_dz=0.102)
    errs = _errors(make_plan(problem, pick_place_steps(parts)), problem)
    assert any(
        e.startswith("step 3 (move, holding)") and "carried object touches the table" in e
        for e in errs
    ), errs


def test_carried_object_hits_clutter():
    tall = Clutter(
        pose=np.array([0.5, 0.06, 0.09, 1.0, 0, 0, 0]),
        half_size=(0.05, 0.01, 0.09),
        source={"box": [0.05, 0.01, 0.09]},
    )
    low = Clutter(
        pose=np.array([0.5, 0.06, 0.03, 1.0, 0, 0, 0]),
        half_size=(0.05, 0.01, 0.03),
        source={"box": [0.05, 0.01, 0.03]},
    )
    prob_low = box_problem(dy=0.12, clutter=(low,))
    parts = pick_place_parts(prob_low)
    steps = pick_place_steps(parts)
    assert check_plan(make_plan(prob_low, steps), prob_low).ok
    prob_tall = box_problem(dy=0.12, clutter=(tall,))
    errs = _errors(make_plan(prob_tall, steps), prob_tall)
    assert any(
        e.startswith("step 3 (move, holding)") and "carried object touches clutter" in e
        for e in errs
    ), errs


def test_two_stage_plan_with_reorientation_pose(problem):
    steps, mid = two_stage_steps(problem)
    report = check_plan(make_plan(problem, steps, reorientation_poses=[mid]), problem)
    assert report.ok, report.errors
    assert report.stats["n_releases"] == 2
    # Without the intermediate pose in reorientation_poses the first release is at the wrong spot.
    errs = _errors(make_plan(problem, steps), problem)
    assert any("step 4 (release 0)" in e and "from the goal pose" in e for e in errs), errs
    assert any("step 10 (release 1): one release too many" in e for e in errs), errs


def test_wrong_reorientation_poses(plan, problem):
    far = problem.goal_pose.copy()
    far[0] += 0.1
    bad = make_plan(problem, list(plan.steps), reorientation_poses=[far])
    errs = _errors(bad, problem)
    assert any("step 4 (release 0)" in e and "reorientation_poses[0]" in e for e in errs), errs
    assert any("1 release(s), expected 2" in e for e in errs), errs


def test_plan_must_end_released(plan, problem):
    errs = _errors(make_plan(problem, list(plan.steps[:4])), problem)
    assert any("ends while still holding" in e for e in errs), errs


def test_no_solution_plans(problem):
    ok = Plan(
        status="no_solution",
        reason="IK failed for every grasp",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
    )
    assert check_plan(ok, problem).ok
    bad = Plan(
        status="no_solution",
        start_pose=problem.start_pose,
        goal_pose=problem.goal_pose,
        steps=[Step.release()],
    )
    report = check_plan(bad, problem)
    assert not report.ok and len(report.errors) == 2
    with pytest.raises(InvalidPlan, match="no_solution plan must have no steps"):
        report.raise_if_invalid()


def test_plan_for_another_problem(plan):
    other = box_problem(dy=0.05)
    errs = _errors(plan, other)
    assert any("plan: goal_pose differs from the problem's" in e for e in errs), errs


# ---------------------------------------------------------------------------------------------
# Files


def test_save_load_roundtrip(plan, problem, tmp_path):
    path = save_plan(plan, tmp_path / "sub" / "p.json", problem)
    plan_file, problem_file, scene_file = plan_paths(path)
    assert plan_file.is_file() and problem_file.is_file() and scene_file.is_file()
    data = json.loads(plan_file.read_text())
    assert data["format"] == "mjx_reorient.plan/1"
    assert data["problem"] == "p.problem.json" and data["scene"] == "p.scene.xml"
    assert data["arm_joints"] == list(robot.ARM_JOINTS)
    assert [s["kind"] for s in data["steps"]] == [
        "move",
        "move",
        "grasp",
        "move",
        "release",
        "move",
    ]
    assert data["steps"][3]["holding"] is True and data["stats"] == {"n": 3}
    loaded, prob = load_plan(plan_file)
    assert loaded.problem_file == "p.problem.json"
    for a, b in zip(loaded.steps, plan.steps, strict=True):
        assert a.kind == b.kind and a.holding == b.holding and a.width == b.width
        if a.q is not None:
            np.testing.assert_array_equal(a.q, b.q)
    assert loaded.cost == plan.cost and loaded.anytime.shape == (2, 2)
    np.testing.assert_allclose(prob.start_pose, problem.start_pose)
    assert check_plan(loaded, prob).ok
    # The scene file loads in MuJoCo on its own.
    model = mujoco.MjModel.from_xml_path(str(scene_file))
    assert model.nu == 8


def test_plan_scene_file_is_read(plan, problem, tmp_path):
    path = save_plan(plan, tmp_path / "p.json", problem)
    loaded, prob, scene = load_plan_scene(path)
    model = mujoco.MjModel.from_xml_path(str(plan_paths(path)[2]))
    assert scene_mismatch(model, scene.model) is None
    assert check_plan(loaded, prob, scene=scene).ok
    # the scene of the same problem with the object 1 cm further along x
    moved = problem.start_pose.copy()
    moved[0] += 0.01
    write_scene_xml(dataclasses.replace(problem, start_pose=moved), plan_paths(path)[2])
    with pytest.raises(InvalidPlan, match="does not match problem file .*body 'object'"):
        load_plan(path)
    plan_paths(path)[2].unlink()
    with pytest.raises(InvalidPlan, match="scene file .* not found"):
        load_plan(path)
    data = json.loads(path.read_text())
    data.pop("scene")
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidPlan, match='"scene" must name the scene MJCF'):
        load_plan(path)


def _write(tmp_path, data, problem=None) -> str:
    if problem is not None:
        save_problem(problem, tmp_path / "p.problem.json")
    path = tmp_path / "p.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


@pytest.fixture
def good_dict(plan) -> dict:
    d = plan.to_dict()
    d["problem"] = "p.problem.json"
    d["scene"] = None
    d["stats"] = {}
    return d


@pytest.mark.parametrize(
    "mutate, message",
    [
        (
            lambda d: d.update(format="mjx_reorient.plan/0"),
            'plan: "format" must be "mjx_reorient.plan/1"',
        ),
        (lambda d: d.pop("steps"), "missing required field(s) ['steps']"),
        (lambda d: d.update(extra=1), "unknown field(s) ['extra']"),
        (lambda d: d.update(status="maybe"), "status 'maybe' is unknown"),
        (lambda d: d.update(start_pose=[0, 0, 0]), "start_pose: expected shape (7,), got (3,)"),
        (
            lambda d: d["steps"][0].update(q=[[0.0] * 6]),
            "steps[0] (move): move q: expected shape (N, 7), got (1, 6)",
        ),
        (
            lambda d: d["steps"][0]["q"][1].__setitem__(2, float("nan")),
            "steps[0] (move): move q: contains NaN",
        ),
        (lambda d: d["steps"][2].update(kind="wiggle"), "steps[2]: unknown step kind 'wiggle'"),
        (lambda d: d["steps"][2].pop("width"), 'steps[2] (grasp): missing field "width"'),
        (
            lambda d: d["steps"][3].update(holding="yes"),
            "steps[3] (move): holding: expected true or false",
        ),
        (lambda d: d.update(arm_joints=["j1"]), "arm_joints: expected ['joint1'"),
        (
            lambda d: d.update(status="no_solution", steps=[]),
            'a no_solution plan needs a non-empty "reason"',
        ),
        (lambda d: d.update(cost="cheap"), "cost: expected a number"),
    ],
)
def test_load_plan_errors(tmp_path, good_dict, problem, mutate, message):
    mutate(good_dict)
    path = _write(tmp_path, good_dict, problem)
    with pytest.raises(InvalidPlan) as e:
        load_plan(path)
    msg = str(e.value)
    assert message in msg and "\n" not in msg and msg.startswith(path), msg


def test_load_plan_file_errors(tmp_path, good_dict, problem):
    with pytest.raises(InvalidPlan, match="cannot read plan file") as e:
        load_plan(tmp_path / "missing.json")
    assert "\n" not in str(e.value)
    with pytest.raises(InvalidPlan, match=r"not valid JSON \(.* at line 1\)"):
        load_plan(_write(tmp_path, '{"format": '))
    with pytest.raises(InvalidPlan, match="problem file .*p.problem.json not found"):
        load_plan(_write(tmp_path, good_dict))
    save_problem(problem, tmp_path / "p.problem.json")
    bad = json.loads((tmp_path / "p.problem.json").read_text())
    bad["start_pose"][2] += 0.05  # floating
    (tmp_path / "p.problem.json").write_text(json.dumps(bad))
    with pytest.raises(InvalidPlan, match="invalid problem file: .*floating 50.0 mm") as e:
        load_plan(_write(tmp_path, good_dict))
    assert "\n" not in str(e.value)


def test_step_and_plan_constructors_validate(problem):
    with pytest.raises(InvalidPlan, match="unknown"):
        Step("jump")
    with pytest.raises(InvalidPlan, match="needs a width"):
        Step("grasp")
    with pytest.raises(InvalidPlan, match="NaN"):
        Step.move([[0.0] * 6 + [math.nan]])
    with pytest.raises(InvalidPlan, match="quaternion norm"):
        Plan(status="solved", start_pose=[0, 0, 0, 2, 0, 0, 0], goal_pose=problem.goal_pose)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.tuples(st.just("move"), st.booleans(), st.integers(1, 4), st.integers(0, 2**16)),
            st.tuples(st.just("grasp"), st.floats(0.0, 0.08)),
            st.tuples(st.just("release"), st.one_of(st.none(), st.floats(0.0, 0.08))),
        ),
        max_size=6,
    )
)
def test_dict_roundtrip_property(spec):
    steps = []
    for s in spec:
        if s[0] == "move":
            q = np.random.default_rng(s[3]).uniform(-1, 1, size=(s[2], 7))
            steps.append(Step.move(q, s[1]))
        elif s[0] == "grasp":
            steps.append(Step.grasp(s[1]))
        else:
            steps.append(Step.release(s[1]))
    pose = [0.5, 0.0, 0.02, 1.0, 0.0, 0.0, 0.0]
    plan = Plan(status="solved", start_pose=pose, goal_pose=pose, steps=steps)
    back = Plan.from_dict(json.loads(json.dumps(plan.to_dict() | {"problem": "x.json"})))
    assert [(s.kind, s.holding, s.width) for s in back.steps] == [
        (s.kind, s.holding, s.width) for s in steps
    ]
    for a, b in zip(back.steps, steps, strict=True):
        if a.q is not None:
            np.testing.assert_array_equal(a.q, b.q)
