"""Tests of mjx_reorient.diskcache: damaged entries are misses that heal, concurrent writers."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from mjx_reorient import diskcache
from mjx_reorient.motion import grasps
from mjx_reorient.world import library

FIELDS = ("a", "b")


def _entry(tmp_path, monkeypatch):
    monkeypatch.setenv(diskcache.ENV, str(tmp_path))
    path = diskcache.cache_dir() / "t" / "entry.npz"
    diskcache.write_npz(path, a=np.arange(1000.0), b=np.ones((10, 3)))
    return path


def test_round_trip_and_missing_is_silent(tmp_path, monkeypatch, capsys):
    path = _entry(tmp_path, monkeypatch)
    z = diskcache.read_npz(path, FIELDS)
    np.testing.assert_array_equal(z["a"], np.arange(1000.0))
    assert diskcache.read_npz(path.with_name("absent.npz"), FIELDS) is None
    assert capsys.readouterr().err == ""
    assert not list(path.parent.glob("*.tmp"))


@pytest.mark.parametrize(
    "damage",
    ["truncated", "garbage", "flipped_byte", "empty", "missing_array", "refused"],
)
def test_damaged_entry_is_a_miss_with_one_warning(tmp_path, monkeypatch, capsys, damage):
    path = _entry(tmp_path, monkeypatch)
    raw = path.read_bytes()
    check = None
    if damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\x00garbage, not an npz file\n" * 40)
    elif damage == "flipped_byte":  # inside the first array's data: the zip CRC fails
        bad = bytearray(raw)
        bad[400] ^= 0xFF
        path.write_bytes(bytes(bad))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "missing_array":
        diskcache.write_npz(path, a=np.arange(3.0))
    else:
        check = lambda z: z["a"].shape == (5,)  # noqa: E731
    assert diskcache.read_npz(path, FIELDS, check=check) is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning: cache entry" in err and str(path) in err
    diskcache.write_npz(path, a=np.arange(5.0), b=np.zeros(2))  # the caller's rewrite heals it
    z = diskcache.read_npz(path, FIELDS, check=check)
    np.testing.assert_array_equal(z["a"], np.arange(5.0))
    assert capsys.readouterr().err == ""


_WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from pathlib import Path
    from mjx_reorient import diskcache
    path, k, n = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    for i in range(n):
        v = float(k * 100000 + i)
        diskcache.write_npz(path, a=np.full(20000, v), b=np.full((500, 3), v))
    """
)


def test_two_processes_filling_one_entry(tmp_path, monkeypatch, capsys):
    """Two real processes rewrite the same entry while this one reads it: every read is whole
    (both arrays from the same write), none warns, and no temporary file is left behind."""
    monkeypatch.setenv(diskcache.ENV, str(tmp_path))
    path = tmp_path / "t" / "entry.npz"
    procs = [
        subprocess.Popen([sys.executable, "-c", _WRITER, str(path), str(k), "150"]) for k in (1, 2)
    ]
    reads, seen = 0, set()
    deadline = time.monotonic() + 120
    while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
        existed = path.exists()  # before the read: a writer may create it during the read
        z = diskcache.read_npz(path, FIELDS)
        if z is None:
            assert not existed, "an existing entry read as a miss"
            continue
        a, b = z["a"], z["b"]
        assert a.shape == (20000,) and b.shape == (500, 3)
        assert np.all(a == a[0]) and np.all(b == a[0]), "arrays of two different writes"
        seen.add(int(a[0]) // 100000)
        reads += 1
    assert all(p.wait(timeout=60) == 0 for p in procs)
    assert reads > 0
    final = diskcache.read_npz(path, FIELDS)
    assert final is not None and final["a"][0] in (100149.0, 200149.0)
    assert capsys.readouterr().err == ""
    assert not list(path.parent.glob("*.tmp"))


def test_grasp_entry_heals(tmp_path, monkeypatch, capsys):
    """A truncated or altered grasp entry is recomputed (one warning) and rewritten whole."""
    monkeypatch.setenv(diskcache.ENV, str(tmp_path))
    obj = library.load_library_object("box_02")
    cfg = grasps.GraspConfig(seed=11)
    grasps._OBJECT_CACHE.clear()
    first = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
    (entry,) = (tmp_path / "grasps").glob("*.npz")
    raw = entry.read_bytes()
    for damaged in (raw[: len(raw) // 3], b"PK\x03\x04" + b"\x00" * 64):
        entry.write_bytes(damaged)
        grasps._OBJECT_CACHE.clear()  # as in a new process
        again = grasps.AntipodalGraspPlanner(cfg).object_grasps(obj)
        np.testing.assert_array_equal(first.tcp, again.tcp)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "unreadable" in err
        assert entry.read_bytes() == raw  # rewritten, whole
    # an entry of the wrong shapes (a valid npz) is refused as well
    diskcache.write_npz(
        entry,
        tcp=np.zeros((3, 4, 4)),
        width=np.zeros(2),
        quality=np.zeros(3),
        contacts=np.zeros((3, 2, 3)),
        index=np.arange(3),
        hold=np.ones(3),
    )
    grasps._OBJECT_CACHE.clear()
    np.testing.assert_array_equal(
        grasps.AntipodalGraspPlanner(cfg).object_grasps(obj).tcp, first.tcp
    )
    assert "wrong shapes" in capsys.readouterr().err


_GRASP_WRITER = textwrap.dedent(
    """
    from mjx_reorient.motion import grasps
    from mjx_reorient.world import library
    g = grasps.AntipodalGraspPlanner(grasps.GraspConfig(seed=13)).object_grasps(
        library.load_library_object("mug_01"))
    print(len(g))
    """
)


def test_two_processes_computing_one_object(tmp_path, monkeypatch, capsys):
    """Two solver processes filling the same grasp entry at once leave a whole, equal entry."""
    monkeypatch.setenv(diskcache.ENV, str(tmp_path))
    procs = [
        subprocess.Popen([sys.executable, "-c", _GRASP_WRITER], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    (entry,) = (tmp_path / "grasps").glob("*.npz")
    assert not list((tmp_path / "grasps").glob("*.tmp"))
    grasps._OBJECT_CACHE.clear()
    here = grasps.AntipodalGraspPlanner(grasps.GraspConfig(seed=13)).object_grasps(
        library.load_library_object("mug_01")
    )
    assert {int(o) for o in outs} == {len(here)}
    assert capsys.readouterr().err == ""
