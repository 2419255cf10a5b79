"""The scene-aware PCE features of a solver-domain labels split (numpy; cached beside the labels).

The labels (:mod:`mjx_reorient.batch.labels`, ``--queries solver``) keep each segment's scene row,
poses and grasp rows; its scene is rebuilt from ``metadata.json`` (``sample_problem(seed,
object_name=...)`` and the candidate set, as :class:`~mjx_reorient.batch.queries.SceneSet` made
them, without the grasp filter), and :func:`~mjx_reorient.batch.segment_features.segment_features`
computes the features the solver computes at solve time. Rows without a usable grasp
(``kind == -1``) are dropped: the solver never prices them.

The result is cached as ``features_<FEATURE_SET>_<split>.npz`` in the labels folder, keyed by the
SHA-256 of the labels file and of the feature code, so a change of either recomputes it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjx_reorient.batch import segment_features as sf
from mjx_reorient.errors import InvalidConfig

__all__ = [
    "LabelFeatures",
    "scene_geometries",
    "load_rows",
    "scene_segments",
    "label_features",
    "label_dirs",
    "load_features",
    "data_key",
    "code_key",
]


@dataclass(frozen=True)
class LabelFeatures:
    """A labels split as the scene-aware PCE sees it (rows with a usable grasp only).

    Attributes:
        x: (N, F) float32 features (:func:`segment_features.feature_names`).
        cost: (N,) float32 segment cost ``m`` (20 = failure).
        success: (N,) bool.
        scene_id: (N,) scene row of each sample; object: (N,) the scene's object name.
        kind: (N,) 0 free from home, 1 regrasp, 2 carry.
        q_start, q_goal: (N, 7) the label pipeline's joint configurations (NaN where unknown).
        source: the labels folder and split.
    """

    x: np.ndarray
    cost: np.ndarray
    success: np.ndarray
    scene_id: np.ndarray
    object: np.ndarray
    kind: np.ndarray
    q_start: np.ndarray
    q_goal: np.ndarray
    source: str

    def __len__(self) -> int:
        return len(self.cost)

    def subset(self, rows: np.ndarray) -> LabelFeatures:
        kw = {k: getattr(self, k)[rows] for k in self.__dataclass_fields__ if k != "source"}
        return LabelFeatures(**kw, source=self.source)


def code_key() -> str:
    """SHA-256 of the feature code (this module's, :mod:`segment_features`' and the IK rows'
    of :mod:`mjx_reorient.motion.ik_rows`)."""
    from mjx_reorient.motion import ik_rows

    h = hashlib.sha256()
    for mod in (sf, __import__(__name__, fromlist=["x"]), ik_rows):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:16]


def _file_key(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def scene_geometries(labels_dir: str | Path, scene_rows) -> dict[int, tuple]:
    """``{row: (SceneGeometry, poses (P, 7))}`` of the labels' scenes ``scene_rows``."""
    from mjx_reorient.world.problem import SampleConfig, sample_problem

    d = Path(labels_dir)
    cfg = json.loads((d / "config.json").read_text())["config"]
    scenes = _scenes(d, cfg)
    out = {}
    for r in sorted({int(s) for s in scene_rows}):
        sc = scenes[r]
        seed, name = int(sc["seed"]), sc["object"]
        prob = sample_problem(seed, SampleConfig(n_clutter=int(cfg["n_clutter"])), object_name=name)
        m, n = int(cfg.get("m", 5)), int(cfg.get("n", 6))
        cands = prob.candidate_poses(m, n, seed=seed)
        poses = np.concatenate([np.asarray(prob.start_pose, float)[None], cands])
        if "n_poses" in sc and int(sc["n_poses"]) != len(poses):
            raise InvalidConfig(
                f"{d}: scene {r} (seed {seed}) has {sc['n_poses']} poses in metadata.json, "
                f"{len(poses)} rebuilt (labels made by another version)"
            )
        out[r] = (sf.SceneGeometry.from_problem(prob), poses)
    return out


def _check_poses(d, s, poses, pa, pb, carry, start, goal) -> None:
    """The rebuilt poses must be the labels' own: a carry keeps the object in the hand, so
    ``T(p_b)^-1 goal_tcp == T(p_a)^-1 start_tcp`` (a candidate set made by other code differs)."""
    from mjx_reorient.geometry import invert, pose_to_matrix

    rows = np.flatnonzero(carry)
    if not len(rows):
        return
    if max(pa[rows].max(), pb[rows].max()) >= len(poses):
        raise InvalidConfig(
            f"{d}: scene {s} has pose rows up to {max(pa[rows].max(), pb[rows].max())}, "
            f"{len(poses)} poses rebuilt (labels made by another version of the candidate set)"
        )
    ta, tb = pose_to_matrix(poses[pa[rows]]), pose_to_matrix(poses[pb[rows]])
    ea = np.einsum("nij,njk->nik", np.stack([invert(t) for t in ta]), start[rows])
    eb = np.einsum("nij,njk->nik", np.stack([invert(t) for t in tb]), goal[rows])
    bad = np.abs(ea - eb).max(axis=(1, 2)) > 1e-4
    if bad.mean() > 0.01:
        raise InvalidConfig(
            f"{d}: scene {s}: {int(bad.sum())} of {len(rows)} carries do not match the rebuilt "
            "poses (labels made by another version of the candidate set)"
        )


def _scenes(d: Path, cfg: dict) -> list[dict]:
    """``[{"seed", "object", ...}]`` per scene row: ``metadata.json``'s, or (a run still going)
    rebuilt from ``config.json`` as :class:`~mjx_reorient.batch.queries.SceneSet` draws them."""
    meta = d / "metadata.json"
    if meta.is_file():
        scenes = json.loads(meta.read_text()).get("scenes")
        if scenes and all("object" in s for s in scenes):
            return scenes
    from mjx_reorient.batch.label_config import object_names

    names = object_names(cfg["objects"])
    return [
        {
            "seed": int(s),
            "object": names[int(np.random.default_rng([int(s), 7]).integers(len(names)))],
        }
        for s in cfg["scene_seeds"]
    ]


def load_rows(labels_dir: str | Path, split: str) -> tuple[dict, str]:
    """The arrays of ``split`` and a key of their content: ``<split>.npz`` when the run is
    finished, else the rows of the chunks written so far (a run still going: training can start
    on what exists)."""
    try:  # batch/labels.py is being split (its files in batch/label_files.py)
        from mjx_reorient.batch.label_files import load_labels
    except ImportError:
        from mjx_reorient.batch.labels import load_labels

    d = Path(labels_dir)
    f = d / f"{split}.npz"
    if f.is_file():
        return load_labels(d, split), _file_key(f)
    cfg = json.loads((d / "config.json").read_text())["config"]
    n_train = int(cfg["n_train"])
    files = sorted((d / "chunks").glob("chunk_*.npz"))
    parts, h = [], hashlib.sha256()
    for p in files:
        try:
            with np.load(p) as z:
                parts.append({k: z[k] for k in z.files})
        except (OSError, ValueError, EOFError):
            continue  # being written
        h.update(p.name.encode())
    if not parts:
        raise InvalidConfig(f"{d}: no {split}.npz and no finished chunk yet")
    data = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}
    idx = data["index"]
    rows = idx < n_train if split == "train" else idx >= n_train
    if not rows.any():
        raise InvalidConfig(f"{d}: no {split} rows in the chunks written so far")
    return {k: v[rows] for k, v in data.items()}, f"chunks{len(parts)}-{h.hexdigest()[:12]}"


def scene_segments(labels_dir: str | Path, lab: dict, keep: np.ndarray):
    """Per scene of solver-domain label rows ``lab[keep]`` (``lab`` as :func:`load_rows` reads
    it from ``labels_dir``): ``(scene id, rows into keep, scene geometry, Segments)``, with the
    rebuilt poses checked against the labels' own (``InvalidConfig`` where they differ)."""
    from mjx_reorient.geometry import pose_to_matrix

    d = Path(labels_dir)
    kind = np.asarray(lab["kind"])[keep]
    sid = np.asarray(lab["scene_id"])[keep]
    start = pose_to_matrix(np.asarray(lab["start_pose"])[keep])
    goal = pose_to_matrix(np.asarray(lab["goal_pose"])[keep])
    pa = np.asarray(lab["pose_a"])[keep]
    pb = np.asarray(lab["pose_b"])[keep]
    final = np.asarray(lab["final_retreat"])[keep].astype(bool)
    width = np.asarray(lab["width"])[keep]
    carry = kind == 2
    obj_row = np.where(carry, pa, pb)
    for s, (g, poses) in scene_geometries(d, sid).items():
        rows = np.flatnonzero(sid == s)
        _check_poses(d, s, poses, pa[rows], pb[rows], carry[rows], start[rows], goal[rows])
        seg = sf.Segments(
            start_tcp=start[rows],
            goal_tcp=goal[rows],
            carrying=carry[rows],
            retreat_first=kind[rows] == 1,
            final_retreat=final[rows],
            obj_start=pose_to_matrix(poses[obj_row[rows]]),
            width=width[rows],
        )
        yield s, rows, g, seg


def label_features(labels_dir: str | Path, split: str, cache: bool = True) -> LabelFeatures:
    """The features of ``labels_dir``'s ``split`` (``"train"`` or ``"test"``), cached.

    Raises:
        InvalidConfig: a missing or non-solver-domain labels folder.
    """
    d = Path(labels_dir)
    if not (d / "config.json").is_file():
        raise InvalidConfig(f"{d}: not a labels folder (no config.json)")
    lab, data_key = load_rows(d, split)
    key = f"{data_key}-{code_key()}"
    cpath = d / f"features_{sf.FEATURE_SET}_{split}.npz"
    if cache and cpath.is_file():
        with np.load(cpath, allow_pickle=False) as z:
            if str(z["key"]) == key:
                return LabelFeatures(
                    **{k: z[k] for k in LabelFeatures.__dataclass_fields__ if k != "source"},
                    source=f"{d}/{split}",
                )
    if "kind" not in lab:
        raise InvalidConfig(
            f"{d}/{split}: not solver-domain labels (no 'kind'); make them with --queries solver"
        )
    keep = np.flatnonzero(np.asarray(lab["kind"]) >= 0)
    kind = np.asarray(lab["kind"])[keep].astype(np.int8)
    sid = np.asarray(lab["scene_id"])[keep].astype(np.int32)
    x = np.zeros((len(keep), len(sf.feature_names())), np.float32)
    for _, rows, g, seg in scene_segments(d, lab, keep):
        x[rows] = sf.segment_features(g, seg)
    out = LabelFeatures(
        x=x,
        cost=np.asarray(lab["cost"])[keep].astype(np.float32),
        success=np.asarray(lab["success"])[keep].astype(bool),
        scene_id=sid,
        object=np.asarray(lab["object_name"])[keep].astype(str),
        kind=kind,
        q_start=np.asarray(lab["q_start"])[keep].astype(np.float32),
        q_goal=np.asarray(lab["q_goal"])[keep].astype(np.float32),
        source=f"{d}/{split}",
    )
    if cache:
        arrays = {k: getattr(out, k) for k in LabelFeatures.__dataclass_fields__ if k != "source"}
        tmp = cpath.with_suffix(".tmp.npz")
        np.savez(tmp, key=np.asarray(key), **arrays)
        tmp.replace(cpath)
    return out


def label_dirs(spec: str) -> list[Path]:
    """Labels folders of ``spec``: comma-separated paths, each may be a glob pattern
    (``out/e15/train_b*``); folders without a ``config.json`` are skipped."""
    import glob

    out: list[Path] = []
    for part in (p.strip() for p in str(spec).split(",")):
        if not part:
            continue
        hits = sorted(glob.glob(part)) if any(c in part for c in "*?[") else [part]
        out += [Path(h) for h in hits if (Path(h) / "config.json").is_file()]
    if not out:
        raise InvalidConfig(f"labels {spec!r}: no labels folder (with a config.json) found")
    return out


def load_features(spec: str, split: str) -> LabelFeatures:
    """:func:`label_features` of every folder of ``spec`` (:func:`label_dirs`) concatenated,
    scene rows made distinct across folders (folder ``i``'s scene ``s`` becomes ``i * 100000 + s``);
    folders with no rows of ``split`` yet are skipped."""
    parts = []
    for i, d in enumerate(label_dirs(spec)):
        try:
            f = label_features(d, split)
        except InvalidConfig:
            continue
        parts.append(LabelFeatures(**{**f.__dict__, "scene_id": f.scene_id + 100000 * i}))
    if not parts:
        raise InvalidConfig(f"labels {spec!r}: no {split} rows in any folder")
    kw = {
        k: np.concatenate([getattr(p, k) for p in parts])
        for k in LabelFeatures.__dataclass_fields__
        if k != "source"
    }
    return LabelFeatures(**kw, source=";".join(p.source for p in parts))


def data_key(spec: str, split: str) -> list[dict]:
    """Provenance of ``spec``'s ``split``: per folder its path, rows and content key."""
    out = []
    for d in label_dirs(spec):
        try:
            lab, key = load_rows(d, split)
        except InvalidConfig:
            continue
        out.append({"labels": str(d), "rows": int(len(lab["cost"])), "key": key})
    return out
