"""Seeing plans: ``render`` (MP4 + key-frame strip, replay and physics) and ``plot`` (anytime curve).

The plans are the test-only IK pick-and-place of ``tests/plan_builders.py`` (one grasp, one release),
saved with :func:`save_plan` and rendered through the CLI in a subprocess, which sets up OSMesa
before MuJoCo is imported.
"""

from __future__ import annotations

import ctypes.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from plan_builders import box_problem, make_plan, pick_place_parts, pick_place_steps

from mjx_reorient.cli.main import main
from mjx_reorient.errors import InvalidConfig, InvalidPlan
from mjx_reorient.motion.plan import Plan, save_plan

pytestmark = pytest.mark.skipif(
    not ctypes.util.find_library("OSMesa"), reason="offscreen rendering needs libosmesa6"
)

W, H = 160, 120


def cli(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mjx_reorient.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    problem = box_problem()
    plan = make_plan(problem, pick_place_steps(pick_place_parts(problem)))
    plan = Plan(
        **{**plan.__dict__, "anytime": np.array([[0.4, 120.0], [1.1, 95.5]]), "time_s": 2.0}
    )
    return save_plan(plan, tmp_path_factory.mktemp("plan") / "plan.json", problem)


def _decode(path: Path) -> tuple[dict, list[np.ndarray]]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = gen.__next__()
    w, h = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen]
    return meta, frames


def _tiles(strip: np.ndarray, n: int) -> list[np.ndarray]:
    w = (strip.shape[1] - 4 * (n - 1)) // n
    return [strip[:, k * (w + 4) : k * (w + 4) + w] for k in range(n)]


@pytest.fixture(scope="module")
def replayed(plan_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    r = cli("render", plan_file, "--out", out / "plan.mp4", "--strip", out / "strip.png",
            "--size", f"{W}x{H}", "--fps", 10)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out, r.stdout


def test_replay_video_decodes_to_frames_of_the_right_size(replayed):
    out, stdout = replayed
    meta, frames = _decode(out / "plan.mp4")
    assert tuple(meta["size"]) == (W, H)
    assert meta["fps"] == pytest.approx(10)
    n = int(stdout.split(" frames")[0].split()[-1])  # "..., 57 frames, 4 key frames ..."
    assert len(frames) == n > 20
    assert all(f.shape == (H, W, 3) for f in frames)
    # the arm moves: the first and the middle frame differ clearly
    assert np.abs(frames[0].astype(int) - frames[len(frames) // 2]).mean() > 2.0


def test_strip_has_one_distinct_tile_per_key_frame(replayed):
    from PIL import Image

    out, _ = replayed
    strip = np.asarray(Image.open(out / "strip.png").convert("RGB")).astype(int)
    assert strip.shape[0] == 240 and strip.std() > 10
    tiles = _tiles(strip, 4)  # start, grasp, release, end
    assert all(t.std() > 10 for t in tiles)
    for a, b in zip(tiles, tiles[1:], strict=False):
        assert np.abs(a - b).mean() > 1.0


def test_goal_ghost_is_drawn(replayed):
    # the goal pose 8 cm from the box: its green ghost is in the start frame
    from PIL import Image

    out, _ = replayed
    start = _tiles(np.asarray(Image.open(out / "strip.png").convert("RGB")).astype(int), 4)[0]
    green = (start[..., 1] > start[..., 0] + 40) & (start[..., 1] > start[..., 2] + 40)
    assert green.sum() > 30


def test_physics_video(plan_file, tmp_path):
    r = cli("render", plan_file, "--physics", "--out", tmp_path / "run.mp4",
            "--size", f"{W}x{H}", "--fps", 5)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert "success" in r.stdout
    meta, frames = _decode(tmp_path / "run.mp4")
    assert tuple(meta["size"]) == (W, H) and len(frames) > 10


def test_plot(plan_file, tmp_path):
    from PIL import Image

    assert main(["plot", str(plan_file), "--out", str(tmp_path / "curve.png")]) == 0
    img = np.asarray(Image.open(tmp_path / "curve.png").convert("RGB")).astype(int)
    assert img.shape[0] > 200 and img.std() > 10
    blue = (img[..., 2] > 150) & (img[..., 0] < 80)  # the curve's tab:blue
    assert blue.sum() > 100


def test_plot_without_trace_is_refused(tmp_path):
    from mjx_reorient.viz.plot import plot_anytime

    problem = box_problem()
    plan = Plan(
        status="no_solution", reason="x", start_pose=problem.start_pose, goal_pose=problem.goal_pose
    )
    with pytest.raises(InvalidPlan, match="no anytime trace"):
        plot_anytime(plan, tmp_path / "c.png")
    assert not (tmp_path / "c.png").exists()


def test_bad_input_is_one_line(plan_file, tmp_path, capsys):
    problem = box_problem()
    nosol = save_plan(
        Plan(
            status="no_solution",
            reason="nothing",
            start_pose=problem.start_pose,
            goal_pose=problem.goal_pose,
        ),
        tmp_path / "nosol.json",
        problem,
    )
    for args, pattern in (
        (("render", nosol, "--out", tmp_path / "a.mp4"), "nothing to render"),
        (("render", plan_file), "--out"),
        (("render", plan_file, "--out", tmp_path / "a.avi"), "only .mp4"),
        (("render", plan_file, "--out", tmp_path / "a.mp4", "--size", "161x120"), "even"),
        (("render", tmp_path / "missing.json", "--out", tmp_path / "a.mp4"), "missing.json"),
        (("plot", nosol, "--out", tmp_path / "c.png"), "no anytime trace"),
    ):
        # in-process: each is refused before any rendering
        assert main([str(a) for a in args]) != 0, args
        err = capsys.readouterr().err
        assert pattern in err, (args, err)
        assert len(err.strip().splitlines()) == 1, err


def test_render_config_validation():
    from mjx_reorient.viz.render import RenderConfig

    with pytest.raises(InvalidConfig, match="width"):
        RenderConfig(width=15)
    with pytest.raises(InvalidConfig, match="fps"):
        RenderConfig(fps=0)
    with pytest.raises(InvalidConfig, match="ghost_rgba"):
        RenderConfig(ghost_rgba=(1, 1, 1, 2))


@pytest.mark.slow
def test_execute_video_is_a_real_mp4(plan_file, tmp_path):
    r = cli("execute", plan_file, "--video", tmp_path / "x.mp4")
    assert r.returncode == 0, r.stdout + r.stderr
    meta, frames = _decode(tmp_path / "x.mp4")
    assert tuple(meta["size"]) == (640, 480) and len(frames) > 30
    assert not (tmp_path / "x").exists()  # no folder of PNGs


@pytest.mark.slow
def test_solve_plot(tmp_path):
    from mjx_reorient.world.problem import save_problem

    problem_file = save_problem(box_problem(), tmp_path / "problem.json")
    png = tmp_path / "anytime.png"
    args = ["solve", problem_file, "--solver", "es", "--budget", "20", "--out", tmp_path / "p.json"]
    assert main([str(a) for a in [*args, "--plot", png]]) == 0
    assert png.is_file() and png.stat().st_size > 5000
