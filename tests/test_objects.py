"""Tests of the object library, mesh loading and MuJoCo bodies."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest
import trimesh

from mjx_reorient.errors import InvalidConfig, InvalidMesh
from mjx_reorient.world.decomposition import DecompositionConfig, concavity, decompose
from mjx_reorient.world.library import build_library_object, library_names, load_library_object
from mjx_reorient.world.objects import MAX_HULL_VERTICES, add_object_to_spec, load_mesh_object

IDENTITY = [0.0, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]


def table_scene(obj, pose=IDENTITY, free=True) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.05], pos=[0, 0, -0.05]
    )
    add_object_to_spec(spec, obj, "object", pose, free=free)
    return spec


def test_library_size_and_names():
    names = library_names()
    assert len(names) >= 90
    assert len(set(names)) == len(names)
    assert names == sorted(names)
    assert {"box_00", "cylinder_03", "mug_03", "bottle_01", "lshape_02", "blob_07"} <= set(names)


@pytest.mark.parametrize("name", library_names())
def test_library_object_geometry(name):
    obj = load_library_object(name)
    ext = obj.extents
    assert 0.03 <= ext.max() <= 0.25, ext
    assert ext.min() <= 0.07, ext  # graspable across some direction by the 8 cm Panda hand
    assert 0.03 <= obj.mass <= 0.6
    assert np.allclose(obj.com, 0.0, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)
    for hull in obj.hulls:
        assert len(hull.vertices) <= MAX_HULL_VERTICES
        assert hull.volume > 0
        assert hull.is_convex
    # Origin at the centre of mass: the volume-weighted hull centroids average to zero.
    vols = np.array([h.volume for h in obj.hulls])
    centres = np.array([h.center_mass for h in obj.hulls])
    assert np.allclose(vols @ centres / vols.sum(), 0.0, atol=1e-9)


def test_library_deterministic():
    for name in ["box_03", "mug_02", "blob_05", "bottle_07"]:
        a, b = build_library_object(name), build_library_object(name)
        assert a.mass == b.mass
        assert len(a.hulls) == len(b.hulls)
        for ha, hb in zip(a.hulls, b.hulls, strict=True):
            assert np.array_equal(ha.vertices, hb.vertices)
            assert np.array_equal(ha.faces, hb.faces)
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert load_library_object("box_03") is load_library_object("box_03")


def test_unknown_library_name_lists_valid_ones():
    with pytest.raises(InvalidMesh, match="box_00"):
        load_library_object("teapot_01")
    with pytest.raises(InvalidMesh):
        load_library_object("box_99")


def test_every_library_object_compiles():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[1, 1, 0.05], pos=[0, 0, -0.05])
    for i, name in enumerate(library_names()):
        obj = load_library_object(name)
        one = table_scene(obj).compile()
        bid = mujoco.mj_name2id(one, mujoco.mjtObj.mjOBJ_BODY, "object")
        assert one.body_mass[bid] == pytest.approx(obj.mass)
        assert one.njnt == 1
        # All objects as static clutter in one scene: asset names must not clash.
        add_object_to_spec(spec, obj, f"clutter_{i}", [i * 0.3, 0, 0.2, 1, 0, 0, 0], free=False)
    model = spec.compile()
    assert model.nbody == len(library_names()) + 1


def test_mjx_put_model():
    from mujoco import mjx

    model = table_scene(load_library_object("mug_01")).compile()
    mx = mjx.put_model(model)
    assert mx.ngeom == model.ngeom


def test_geoms_collide_and_have_friction():
    model = table_scene(load_library_object("mug_00")).compile()
    col = [g for g in range(model.ngeom) if model.geom_contype[g] and model.geom_conaffinity[g]]
    assert len(col) == 1 + len(load_library_object("mug_00").hulls)
    obj_geoms = [g for g in col if model.geom_bodyid[g] != 0]
    assert all(model.geom_condim[g] >= 4 for g in obj_geoms)
    assert all(model.geom_friction[g, 0] == pytest.approx(1.0) for g in obj_geoms)


# --- user meshes --------------------------------------------------------------------------


def _check_loaded(obj):
    assert len(obj.hulls) >= 1
    for hull in obj.hulls:
        assert len(hull.vertices) <= MAX_HULL_VERTICES
        assert hull.volume > 0
    assert 0.03 <= obj.mass <= 0.6
    model = table_scene(obj).compile()
    assert model.nmesh >= 2


def test_obj_with_missing_mtl_and_texture(tmp_path):
    box = trimesh.creation.box([0.05, 0.04, 0.03])
    lines = ["mtllib missing.mtl", "usemtl wood"]
    lines += [f"v {x} {y} {z}" for x, y, z in box.vertices]
    lines += ["vt 0 0" for _ in box.vertices]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in box.faces]
    path = tmp_path / "crate.obj"
    path.write_text("\n".join(lines) + "\n")
    obj = load_mesh_object(path)
    assert obj.name == "crate"
    assert np.allclose(obj.extents, [0.05, 0.04, 0.03], atol=1e-6)
    _check_loaded(obj)


def test_keeps_frame_and_scales(tmp_path):
    box = trimesh.creation.box([50.0, 40.0, 30.0])
    box.apply_translation([100.0, 0.0, 15.0])  # millimetres, origin off the object
    path = tmp_path / "offset.stl"
    box.export(path)
    obj = load_mesh_object(path, scale=0.001, name="thing")
    assert obj.name == "thing"
    assert np.allclose(obj.bounds, [[0.075, -0.02, 0.0], [0.125, 0.02, 0.03]], atol=1e-6)
    assert np.allclose(obj.com, [0.1, 0.0, 0.015], atol=1e-6)
    _check_loaded(obj)


def test_non_watertight(tmp_path):
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)  # punch a hole
    mesh.remove_unreferenced_vertices()
    assert not mesh.is_watertight
    path = tmp_path / "holey.obj"
    mesh.export(path)
    obj = load_mesh_object(path)
    _check_loaded(obj)
    assert len(obj.hulls) == 1  # convex up to the hole: one piece, no decomposition
    # The piece lies inside the true surface's hull and reaches within a few mm of every vertex.
    _assert_inside_true_hull(obj)
    hull = obj.hulls[0]
    depth = hull.nearest.signed_distance(np.asarray(obj.mesh.vertices))
    assert depth.min() > -3e-3


def _assert_inside_true_hull(obj):
    from scipy.spatial import ConvexHull

    eq = ConvexHull(np.asarray(obj.mesh.vertices)).equations
    for hull in obj.hulls:
        assert np.max(np.asarray(hull.vertices) @ eq[:, :3].T + eq[:, 3]) < 1e-7
    # Hence the object's lowest point in any orientation is a true-surface vertex.
    assert np.allclose(obj.bounds, [obj.mesh.vertices.min(0), obj.mesh.vertices.max(0)])


def test_ply(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    path = tmp_path / "ball.ply"
    mesh.export(path)
    obj = load_mesh_object(path)
    assert len(obj.hulls[0].vertices) <= MAX_HULL_VERTICES  # 162 sphere vertices reduced
    _check_loaded(obj)


def test_detailed_mesh_loads_quickly(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=7, radius=0.05)  # 327,680 faces
    path = tmp_path / "dense.stl"
    mesh.export(path)
    t0 = time.perf_counter()
    obj = load_mesh_object(path)
    _check_loaded(obj)
    assert time.perf_counter() - t0 < 45.0  # ~13 s idle; qhull of 163k points all on the hull
    assert len(obj.mesh.faces) > 200_000


def test_error_missing_file(tmp_path):
    with pytest.raises(InvalidMesh, match="not found"):
        load_mesh_object(tmp_path / "nope.obj")


BAD_FILES = {
    "empty": ("empty.obj", "", "empty.obj"),
    "garbage_stl": ("garbage.stl", b"this is not a mesh \x00\x01\x02 at all" * 10, "garbage.stl"),
    "garbage_ply": ("garbage.ply", "hello world\n", "garbage.ply"),
    "nan_vertices": (
        "nan.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
        "NaN",
    ),
    "coplanar": (
        "flat.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n",
        "zero volume",
    ),
    "unsupported_format": ("thing.xyz", "1 2 3\n", "unsupported mesh format 'xyz'; valid: obj"),
}
"""A bad mesh file -> (file name, its content, what the one-line InvalidMesh must say)."""


@pytest.mark.parametrize("case", BAD_FILES)
def test_error_bad_file(tmp_path, case):
    name, content, match = BAD_FILES[case]
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(InvalidMesh, match=match):
        load_mesh_object(path)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), "big"])
def test_error_bad_scale(tmp_path, scale):
    path = tmp_path / "box.stl"
    trimesh.creation.box([0.05, 0.05, 0.05]).export(path)
    with pytest.raises(InvalidMesh, match="scale"):
        load_mesh_object(path, scale=scale)


def test_error_directory(tmp_path):
    d = tmp_path / "meshes.obj"
    d.mkdir()
    with pytest.raises(InvalidMesh, match="is a directory"):
        load_mesh_object(d)


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "off", "glb"])
def test_error_binary_garbage(tmp_path, ext):
    path = tmp_path / f"noise.{ext}"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(InvalidMesh, match=f"noise.{ext}") as info:
        load_mesh_object(path)
    assert "\n" not in str(info.value)
    assert "module" not in str(info.value)  # no missing-dependency message


def test_error_too_large_refused_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "big.stl"
    with open(path, "wb") as f:  # a sparse 3 GB file: reading it would take long
        f.truncate(3_000_000_000)
    t0 = time.perf_counter()
    with pytest.raises(InvalidMesh, match="3000.0 MB, over the 200 MB limit"):
        load_mesh_object(path)
    assert time.perf_counter() - t0 < 1.0
    small = tmp_path / "box.stl"
    trimesh.creation.box([0.05, 0.05, 0.05]).export(small)
    with pytest.raises(InvalidMesh, match="over the 0 MB limit"):
        load_mesh_object(small, max_bytes=100)
    monkeypatch.setenv("MJX_REORIENT_MAX_MESH_MB", "0.0001")
    with pytest.raises(InvalidMesh, match="limit"):
        load_mesh_object(small)
    monkeypatch.setenv("MJX_REORIENT_MAX_MESH_MB", "lots")
    with pytest.raises(InvalidMesh, match="MJX_REORIENT_MAX_MESH_MB"):
        load_mesh_object(small)


# --- convex decomposition of concave user meshes ------------------------------------------

FAST = DecompositionConfig(
    method="coacd", resolution=300, mcts_iterations=20, mcts_nodes=10, threshold=0.1
)
"""Low-resolution CoACD settings that keep a test run to a few seconds (the default ``split``
method: tests/test_decomposition.py)."""

CUP = dict(outer=0.04, inner=0.034, height=0.09, bottom=0.008)


def _cup(sections=16) -> trimesh.Trimesh:
    """A watertight cup (outer radius 4 cm, wall 6 mm, 9 cm tall) by revolving its profile."""
    r0, r1, h, b = CUP["outer"], CUP["inner"], CUP["height"], CUP["bottom"]
    profile = np.array([[0, 0], [r0, 0], [r0, h], [r1, h], [r1, b], [0, b]])
    return trimesh.creation.revolve(profile, sections=sections)


def _covered(obj, points) -> np.ndarray:
    """Whether each point (N, 3) is inside some collision piece."""
    inside = np.zeros(len(points), dtype=bool)
    for hull in obj.hulls:
        inside |= hull.nearest.signed_distance(points) > 0
    return inside


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("MJX_REORIENT_CACHE", str(d))
    return d


def test_cup_cavity_is_free_space(tmp_path, cache):
    cup = _cup()
    assert cup.is_watertight
    path = tmp_path / "cup.stl"
    cup.export(path)
    obj = load_mesh_object(path, decomposition=FAST)
    assert 2 <= len(obj.hulls) <= FAST.max_pieces
    for hull in obj.hulls:
        assert len(hull.vertices) <= MAX_HULL_VERTICES
        assert hull.volume > 0 and hull.is_convex
    _assert_inside_true_hull(obj)
    # Inside the cup, well away from the wall and the bottom: free space, at several heights.
    cavity = np.array([[0.0, 0.0, z] for z in (0.03, 0.05, 0.07, 0.085)])
    cavity = np.concatenate([cavity, [[0.015, 0.01, 0.06], [-0.012, -0.015, 0.04]]])
    assert not _covered(obj, cavity).any()
    # The wall and the bottom are solid.
    wall = np.array([[0.037 * np.cos(a), 0.037 * np.sin(a), 0.045] for a in np.linspace(0, 6, 8)])
    assert _covered(obj, wall).mean() >= 0.75
    assert _covered(obj, np.array([[0.0, 0.0, 0.004]])).all()
    # A single hull would fill the cavity.
    one = load_mesh_object(path, decomposition=None)
    assert len(one.hulls) == 1 and _covered(one, cavity).all()
    # The pieces compile in MuJoCo and on MJX.
    from mujoco import mjx

    model = table_scene(obj).compile()
    assert mjx.put_model(model).ngeom == model.ngeom


def test_decomposition_cached_and_deterministic(cache):
    cup = _cup(sections=8)
    t0 = time.perf_counter()
    first, hit = decompose(cup, FAST)
    cold = time.perf_counter() - t0
    assert not hit
    assert len(list((cache / "coacd").glob("*.npz"))) == 1
    t0 = time.perf_counter()
    again, hit = decompose(cup, FAST)
    assert hit and time.perf_counter() - t0 < cold / 3
    fresh, hit = decompose(cup, FAST, use_cache=False)  # same seed, computed anew
    assert not hit
    for pieces in (again, fresh):
        assert len(pieces) == len(first)
        for a, b in zip(first, pieces, strict=True):
            assert np.allclose(np.sort(a.vertices, axis=0), np.sort(b.vertices, axis=0))
    # A corrupt cache entry is recomputed, not trusted.
    entry = next((cache / "coacd").glob("*.npz"))
    entry.write_bytes(b"junk")
    pieces, hit = decompose(cup, FAST)
    assert not hit and len(pieces) == len(first)


def test_convex_meshes_skip_the_decomposition(cache):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    assert concavity(ball) < 2e-3
    assert concavity(_cup()) > 0.02  # the cavity is 3.4 cm from the hull's top
    pieces, hit = decompose(ball)
    assert len(pieces) == 1 and len(pieces[0].vertices) <= MAX_HULL_VERTICES and not hit
    assert not (cache / "coacd").exists()  # nothing worth caching


def test_decomposition_config_validated():
    with pytest.raises(InvalidConfig, match="max_pieces"):
        DecompositionConfig(max_pieces=0)
    with pytest.raises(InvalidConfig, match="threshold"):
        DecompositionConfig(threshold=0.0)
