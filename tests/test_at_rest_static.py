"""The static shortcut of the rest check (motion/at_rest.py): a pose whose centre of mass lies well
inside its support polygon is at rest without a MuJoCo run; narrow, edge and off-table supports
are simulated, and the simulation agrees where the shortcut is taken."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from mjx_reorient.motion import at_rest
from mjx_reorient.world.objects import load_mesh_object


def _box(tmp_path, ext):
    path = tmp_path / f"box_{'_'.join(str(e) for e in ext)}.stl"
    trimesh.creation.box(extents=ext).export(path)
    return load_mesh_object(str(path))


def _on_edge(tilt_deg: float) -> list[float]:
    """The 6 x 4 x 3 cm box tilted about x, its lowest edge on the table."""
    t = math.radians(tilt_deg)
    return [
        0.5,
        0.1,
        0.02 * math.sin(t) + 0.015 * math.cos(t),
        math.cos(t / 2),
        math.sin(t / 2),
        0,
        0,
    ]


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MJX_REORIENT_CACHE", str(tmp_path / "cache"))
    at_rest._MEMO.clear()


def test_margin_of_a_box_on_its_face_is_half_its_short_side(tmp_path):
    obj = _box(tmp_path, (0.06, 0.04, 0.03))
    flat = [0.5, 0.1, 0.015, 1.0, 0.0, 0.0, 0.0]
    assert at_rest.static_margin(obj, flat, 0.0) == pytest.approx(0.02, abs=1e-6)
    floating = [0.5, 0.1, 0.02, 1.0, 0.0, 0.0, 0.0]
    assert at_rest.static_margin(obj, floating, 0.0) == -math.inf
    edge = _on_edge(30.0)  # the support is a line
    assert at_rest.static_margin(obj, edge, 0.0) == -math.inf


def test_wide_face_is_static_and_the_simulation_agrees(tmp_path, monkeypatch):
    obj = _box(tmp_path, (0.06, 0.04, 0.03))
    flat = [0.5, 0.1, 0.015, 1.0, 0.0, 0.0, 0.0]
    sim = at_rest.settle(obj, flat, 0.0, static=False)
    assert sim.method == "simulated" and sim.at_rest() and sim.rot_drift < math.radians(0.5)

    def boom(*a, **k):
        raise AssertionError("simulated")

    monkeypatch.setattr(at_rest, "_simulate", boom)
    fast = at_rest.settle(obj, flat, 0.0)
    assert fast.method == "static" and fast.at_rest() and fast.as_dict()["method"] == "static"
    assert np.array_equal(fast.settled, fast.pose)


def test_narrow_and_tipping_supports_are_simulated(tmp_path, monkeypatch):
    calls = []
    real = at_rest._simulate
    monkeypatch.setattr(at_rest, "_simulate", lambda *a: calls.append(1) or real(*a))
    tall = _box(tmp_path, (0.012, 0.012, 0.10))  # standing: the centre 6 mm inside, below 8 mm
    r = at_rest.settle(tall, [0.5, 0.0, 0.05, 1.0, 0.0, 0.0, 0.0], 0.0)
    assert r.method == "simulated" and len(calls) == 1
    box = _box(tmp_path, (0.06, 0.04, 0.03))
    edge = _on_edge(30.0)
    r = at_rest.settle(box, edge, 0.0)
    assert r.method == "simulated" and not r.at_rest() and len(calls) == 2
