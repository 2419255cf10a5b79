"""The procedural household library: object families as unions of convex pieces, no files.

Each name (``box_00`` ... ``wedge_07``) is built from fixed parameters and a seed of its family
and index, so the same name is the same object in every run; :data:`HELDOUT_OBJECTS` (the last
of each family) are never used in training. The object's frame has its origin at the centre of
mass and axes aligned with the shape.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

from mjx_reorient.errors import InvalidMesh
from mjx_reorient.world.objects import ObjectModel, convex_piece, finish_object, mass_properties

__all__ = [
    "HELDOUT_OBJECTS",
    "build_library_object",
    "library_names",
    "library_split",
    "load_library_object",
]

# ---------------------------------------------------------------------------------------------
# Procedural primitives (point sets whose convex hull is the piece)


def _box_pts(sx, sy, sz, centre=(0.0, 0.0, 0.0)):
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return corners * np.array([sx, sy, sz]) / 2.0 + np.asarray(centre)


def _ring(r, z, sections, phase=0.0):
    a = 2.0 * np.pi * np.arange(sections) / sections + phase
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(sections, z)], axis=1)


def _frustum_pts(r0, r1, z0, z1, sections):
    """Truncated cone (cylinder if r0 == r1, cone if r1 == 0) along z from z0 to z1."""
    top = _ring(r1, z1, sections) if r1 > 0 else np.array([[0.0, 0.0, z1]])
    return np.concatenate([_ring(r0, z0, sections), top])


def _capsule_pts(r, length, sections=12):
    """A pill along z: cylinder of ``length`` with hemispherical ends, <= 50 points."""
    pts = [np.array([[0.0, 0.0, length / 2 + r], [0.0, 0.0, -length / 2 - r]])]
    for lat in (np.pi / 4,):  # one ring per hemisphere, plus the two equator rings below
        rr, dz = r * np.cos(lat), r * np.sin(lat)
        pts += [_ring(rr, length / 2 + dz, sections), _ring(rr, -length / 2 - dz, sections)]
    pts += [_ring(r, length / 2, sections), _ring(r, -length / 2, sections)]
    return np.concatenate(pts)


def _blob_pts(rng, radii, n=40):
    """Random points on a bumpy ellipsoid."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bump = 1.0 + 0.15 * rng.uniform(-1.0, 1.0, size=(n, 1))
    return d * bump * np.asarray(radii)


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _gen_box(rng, i):
    kind = i % 4
    if kind == 0:  # flat: books, boxes of tea
        dims = (_u(rng, 0.08, 0.2), _u(rng, 0.05, 0.14), _u(rng, 0.015, 0.04))
    elif kind == 1:  # cube-ish
        a = _u(rng, 0.035, 0.065)
        dims = (a * _u(rng, 0.9, 1.15), a * _u(rng, 0.9, 1.15), a * _u(rng, 0.85, 1.1))
    elif kind == 2:  # long bars
        dims = (_u(rng, 0.12, 0.24), _u(rng, 0.025, 0.05), _u(rng, 0.025, 0.05))
    else:  # upright cartons
        dims = (_u(rng, 0.04, 0.07), _u(rng, 0.05, 0.1), _u(rng, 0.1, 0.2))
    return [_box_pts(*dims)]


def _gen_cylinder(rng, i):
    sections = 20
    if i % 3 == 2:  # discs / tins
        r, h = _u(rng, 0.04, 0.06), _u(rng, 0.02, 0.04)
    else:  # cans, jars, rods
        r, h = _u(rng, 0.015, 0.035), _u(rng, 0.04, 0.2)
    return [_frustum_pts(r, r, -h / 2, h / 2, sections)]


def _gen_bottle(rng, i):
    r, h = _u(rng, 0.02, 0.034), _u(rng, 0.08, 0.15)
    rn, hs, hn = _u(rng, 0.009, 0.014), _u(rng, 0.015, 0.03), _u(rng, 0.015, 0.04)
    s = 16
    return [
        _frustum_pts(r, r, 0.0, h, s),
        _frustum_pts(r, rn, h, h + hs, s),
        _frustum_pts(rn, rn, h + hs, h + hs + hn, s),
    ]


def _gen_mug(rng, i):
    r, h = _u(rng, 0.028, 0.035), _u(rng, 0.06, 0.1)
    s = 20
    body = _frustum_pts(r, r, 0.0, h, s)
    reach, bar, th = _u(rng, 0.02, 0.03), _u(rng, 0.006, 0.01), _u(rng, 0.008, 0.012)
    x0 = r * np.cos(np.pi / s)  # inner face of the handle sits on the polygon's flat side
    lo, hi = _u(rng, 0.12, 0.2) * h, _u(rng, 0.8, 0.88) * h
    arm_len = reach
    top = _box_pts(arm_len, th, bar, (x0 + arm_len / 2, 0.0, hi - bar / 2))
    bottom = _box_pts(arm_len, th, bar, (x0 + arm_len / 2, 0.0, lo + bar / 2))
    upright = _box_pts(bar, th, hi - lo - 2 * bar, (x0 + arm_len + bar / 2, 0.0, (lo + hi) / 2))
    return [body, top, bottom, upright]


def _gen_cone(rng, i):
    r0, h = _u(rng, 0.022, 0.034), _u(rng, 0.05, 0.14)
    r1 = 0.0 if i % 2 == 0 else r0 * _u(rng, 0.35, 0.7)  # cones and truncated cones (cups)
    if i % 4 == 3:
        r0, r1 = r1, r0  # upside-down truncated cone (a cup)
    return [_frustum_pts(r0, r1, 0.0, h, 20)]


def _gen_lshape(rng, i):
    L, t, w = _u(rng, 0.08, 0.16), _u(rng, 0.02, 0.035), _u(rng, 0.025, 0.06)
    H = _u(rng, 0.05, 0.12)
    base = _box_pts(L, w, t, (L / 2, 0.0, t / 2))
    leg = _box_pts(t, w, H - t, (t / 2, 0.0, t + (H - t) / 2))
    return [base, leg]


def _gen_tshape(rng, i):
    L, t, w = _u(rng, 0.08, 0.16), _u(rng, 0.02, 0.035), _u(rng, 0.025, 0.05)
    H = _u(rng, 0.05, 0.12)
    bar = _box_pts(L, w, t, (0.0, 0.0, H - t / 2))
    stem = _box_pts(t, w, H - t, (0.0, 0.0, (H - t) / 2))
    return [bar, stem]


def _gen_wedge(rng, i):
    a, b, w = _u(rng, 0.06, 0.15), _u(rng, 0.02, 0.06), _u(rng, 0.03, 0.07)
    tri = np.array([[0.0, 0.0], [a, 0.0], [0.0 if i % 2 == 0 else a * 0.5, b]])
    pts = [[x, y, z] for x, z in tri for y in (-w / 2, w / 2)]
    return [np.array(pts)]


def _gen_prism(rng, i):
    sides = (3, 5, 6)[i % 3]
    r, h = _u(rng, 0.015, 0.035), _u(rng, 0.05, 0.2)
    return [_frustum_pts(r, r, -h / 2, h / 2, sides)]


def _gen_pyramid(rng, i):
    r, h = _u(rng, 0.025, 0.034), _u(rng, 0.04, 0.1)
    sides = 4 if i % 2 == 0 else 3
    return [_frustum_pts(r, 0.0, 0.0, h, sides)]


def _gen_blob(rng, i):
    radii = (_u(rng, 0.02, 0.07), _u(rng, 0.02, 0.05), _u(rng, 0.018, 0.034))
    return [_blob_pts(rng, radii)]


def _gen_pill(rng, i):
    r, length = _u(rng, 0.01, 0.03), _u(rng, 0.02, 0.12)
    return [_capsule_pts(r, length)]


# category -> (generator, count); the count sets how many names of that family exist.
_FAMILIES = {
    "box": (_gen_box, 20),
    "cylinder": (_gen_cylinder, 12),
    "bottle": (_gen_bottle, 10),
    "mug": (_gen_mug, 8),
    "cone": (_gen_cone, 8),
    "lshape": (_gen_lshape, 8),
    "tshape": (_gen_tshape, 6),
    "wedge": (_gen_wedge, 8),
    "prism": (_gen_prism, 6),
    "pyramid": (_gen_pyramid, 4),
    "blob": (_gen_blob, 10),
    "pill": (_gen_pill, 6),
}


@functools.lru_cache(maxsize=1)
def library_names() -> list[str]:
    """Names of the library objects, sorted (``box_00`` ... ``wedge_07``)."""
    return sorted(f"{cat}_{i:02d}" for cat, (_, n) in _FAMILIES.items() for i in range(n))


HELDOUT_OBJECTS: tuple[str, ...] = (
    "blob_09",
    "bottle_09",
    "box_19",
    "cone_07",
    "cylinder_11",
    "lshape_07",
    "mug_07",
    "pill_05",
    "prism_05",
    "tshape_05",
)
"""Library objects never used in training (one per family, the last of each): the test objects
of the paper's Table II and of every "unseen objects" figure."""


def library_split(split: str = "all") -> list[str]:
    """Library names of ``split``: ``"all"``, ``"train"`` (all but :data:`HELDOUT_OBJECTS`) or
    ``"test"`` (:data:`HELDOUT_OBJECTS`)."""
    if split == "all":
        return library_names()
    if split == "train":
        return [n for n in library_names() if n not in HELDOUT_OBJECTS]
    if split == "test":
        return list(HELDOUT_OBJECTS)
    raise InvalidMesh(f"unknown library split {split!r}; valid: 'all', 'train', 'test'")


def _parse_name(name: str) -> tuple[str, int]:
    cat, _, idx = str(name).rpartition("_")
    if cat in _FAMILIES and idx.isdigit() and int(idx) < _FAMILIES[cat][1] and len(idx) == 2:
        return cat, int(idx)
    ranges = ", ".join(f"{c}_00..{c}_{n - 1:02d}" for c, (_, n) in _FAMILIES.items())
    raise InvalidMesh(f"unknown library object {name!r}; valid names: {ranges}")


def build_library_object(name: str) -> ObjectModel:
    """Build a library object from its fixed parameters (uncached; see :func:`load_library_object`).

    Raises:
        InvalidMesh: if ``name`` is not a library name.
    """
    cat, idx = _parse_name(name)
    gen, _ = _FAMILIES[cat]
    # One generator per object, seeded from its family and index: stable across runs and
    # independent of which other objects were built.
    seed = [sorted(_FAMILIES).index(cat), idx, 20261212]
    rng = np.random.default_rng(seed)
    pieces = [convex_piece(p) for p in gen(rng, idx)]
    volume, com, inertia = mass_properties(pieces, 1.0)
    for p in pieces:
        p.apply_translation(-com)
    mesh = trimesh.util.concatenate(pieces) if len(pieces) > 1 else pieces[0].copy()
    return finish_object(name, cat, mesh, pieces, np.zeros(3), inertia, volume)


@functools.cache
def load_library_object(name: str) -> ObjectModel:
    """The library object ``name`` (cached; treat the returned meshes as read-only).

    Raises:
        InvalidMesh: if ``name`` is not a library name; the message lists valid ones.
    """
    return build_library_object(name)
