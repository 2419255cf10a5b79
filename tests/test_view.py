"""``mjx-reorient view``: the viser page of a plan, screenshotted in headless Chromium.

Chromium comes from Debian (``chromium``; ``make install`` / ``make system-deps`` installs it, so
CI runs the test). Where it is absent the browser test is skipped with that reason; the other tests
need no browser. The screenshot test took 17 s at load ~9 and 34-40 s at load 10-20 on this
2-core machine.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps

from mjx_reorient.errors import InvalidPlan
from mjx_reorient.motion.plan import Plan, save_plan
from mjx_reorient.viz.view import candidates_of, collect_frames
from mjx_reorient.world.scene import Scene

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def problem():
    return box_problem()


@pytest.fixture(scope="module")
def plan(problem):
    base = make_plan(problem, pick_place_steps(pick_place_parts(problem)))
    cands = [  # one candidate 10 cm off the start, then the goal (the solver's last row)
        {"pose": (problem.start_pose + [0.0, -0.1, 0, 0, 0, 0, 0]).tolist(), "q": 0.25},
        {"pose": problem.goal_pose.tolist(), "q": 0.75},
    ]
    return Plan(**{**base.__dict__, "stats": {"candidates": cands}})


def test_timeline_follows_the_plan(plan, problem):
    scene = Scene(problem)
    fr = collect_frames(plan, problem, scene, fps=10)
    n = len(fr.times)
    assert fr.xpos.shape == (n, scene.model.nbody, 3) and fr.xquat.shape == (
        n,
        scene.model.nbody,
        4,
    )
    assert np.all(np.diff(fr.times) >= 0)
    labels = [fr.keys[k] for k in sorted(fr.keys)]
    assert labels[0] == "start" and labels[-1] == "end"
    assert sum(lab.endswith("_grasp") for lab in labels) == 1
    b = scene.object_body
    # the object starts at the start pose and ends at the goal, carried in between
    assert np.allclose(fr.xpos[0, b], problem.start_pose[:3], atol=1e-6)
    assert np.allclose(fr.xpos[-1, b], problem.goal_pose[:3], atol=2e-3)
    assert fr.xpos[:, b, 2].max() > problem.start_pose[2] + 0.05  # lifted
    assert fr.steps[0] == -1 and fr.steps[-1] == len(plan.steps)


def test_candidates_best_first_and_absent(plan, problem):
    c = candidates_of(plan)
    assert [x["q"] for x in c] == [0.75, 0.25] and c[0]["index"] == 1
    assert [x["goal"] for x in c] == [True, False]  # the last row is the goal
    assert c[0]["pose"].shape == (7,)
    bare = Plan(**{**plan.__dict__, "stats": {}})
    assert candidates_of(bare) == []
    bad = Plan(**{**plan.__dict__, "stats": {"candidates": [{"pose": [1, 2]}]}})
    with pytest.raises(InvalidPlan, match="candidates"):
        candidates_of(bad)


def test_scrubbing_poses_the_bodies(plan, problem):
    from mjx_reorient.viz.view import PlanView

    view = PlanView(plan, problem, Scene(problem), fps=10)
    server = view.serve("127.0.0.1", _free_port())
    try:
        fr, b = view.frames, view.scene.object_body
        assert b in view._bodies and len(view._bodies) > 10  # the object, the Panda's links, ...
        k = len(fr.times) // 2
        view.slider.value = k
        view.show(k)
        assert np.allclose(view._bodies[b].position, fr.xpos[k, b])
        assert np.allclose(view._bodies[b].wxyz, fr.xquat[k, b])
        assert f"t = {fr.times[k]:.2f} s" in view.info.content
        view.playing.value = True
        view.wait(0.5)  # the play loop advances the timeline
        assert int(view.slider.value) > k
    finally:
        server.stop()


def test_view_refuses_a_plan_without_solution(problem):
    from mjx_reorient.viz.view import PlanView

    nosol = Plan(status="no_solution", reason="none", start_pose=problem.start_pose,
                 goal_pose=problem.goal_pose)  # fmt: skip
    with pytest.raises(InvalidPlan, match="nothing to view"):
        PlanView(nosol, problem, Scene(problem))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, proc, timeout: float) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise AssertionError(f"view exited early: {proc.stdout.read()}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on port {port} after {timeout} s")


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (make system-deps)")
def test_page_screenshot_shows_the_robot(plan, problem, tmp_path):
    path = save_plan(plan, tmp_path / "plan.json", problem)
    port = _free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mjx_reorient.cli.main",
            "view",
            str(path),
            "--port",
            str(port),
            "--serve-for",
            "240",
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        _wait_port(port, proc, 120)
        shot = tmp_path / "shot.png"
        subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={tmp_path / 'chromium'}",
             "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--window-size=800,560",
             "--virtual-time-budget=5000", f"--screenshot={shot}", f"http://127.0.0.1:{port}"],
            capture_output=True,
            timeout=180,
        )  # fmt: skip
        assert shot.is_file(), "chromium wrote no screenshot"
    finally:
        proc.terminate()
        proc.wait(30)
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    canvas = img[:, : int(img.shape[1] * 0.6)]  # the 3D canvas (the panel sits on the right)
    assert canvas.std() > 15  # not blank
    r, g, b = canvas[..., 0], canvas[..., 1], canvas[..., 2]
    grey = (np.abs(r - g) < 12) & (np.abs(g - b) < 12)
    robot = grey & (r > 110)  # the Panda's light grey links on the dark background
    box = (r > g + 60) & (r > b + 60)  # the object's red
    ghost = (g > r + 40) & (g > b + 40)  # the goal ghost's green
    assert robot.sum() > 500, robot.sum()
    assert box.sum() > 5 and ghost.sum() > 5, (box.sum(), ghost.sum())
