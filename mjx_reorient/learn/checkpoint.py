"""Orbax checkpoints of the training stages, with the network config beside them.

Layout under a run folder::

    ckpt/<stage>/<step:012d>/state/         Orbax (StandardCheckpointer) pytree of the train state
    ckpt/<stage>/<step:012d>/network.json   network config, enough to rebuild the network
    ckpt/<stage>/<step:012d>/meta.json      stage, step, extra bookkeeping (written last)

``meta.json`` is written after Orbax has finished, so a step folder without it (a run killed while
saving) is ignored by :meth:`Checkpointer.latest_step` and overwritten by the next save. Paths are
made absolute (Orbax fails on relative ones only in a background thread) and saves use
``force=True`` so that a half-written step can be replaced.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from mjx_reorient.errors import MissingCheckpoint

__all__ = ["Checkpointer"]


def _step_dir(root: Path, stage: str, step: int) -> Path:
    return root / stage / f"{int(step):012d}"


class Checkpointer:
    """Saves and restores the train state of each stage.

    Args:
        root: the ``ckpt`` folder of a run (made absolute).
        keep: complete checkpoints kept per stage (older ones are deleted after a save).
    """

    def __init__(self, root: str | Path, keep: int = 3):
        self.root = Path(root).absolute()
        self.keep = int(keep)
        self._orbax = None

    def _ckpt(self):
        if self._orbax is None:
            import orbax.checkpoint as ocp

            self._orbax = ocp.StandardCheckpointer()
        return self._orbax

    def steps(self, stage: str) -> list[int]:
        """Steps of the complete checkpoints of ``stage``, ascending."""
        d = self.root / stage
        if not d.is_dir():
            return []
        out = []
        for p in d.iterdir():
            if p.name.isdigit() and (p / "meta.json").is_file() and (p / "state").is_dir():
                out.append(int(p.name))
        return sorted(out)

    def latest_step(self, stage: str) -> int | None:
        """The last complete step of ``stage``, or None."""
        s = self.steps(stage)
        return s[-1] if s else None

    def save(
        self,
        stage: str,
        step: int,
        state: Any,
        network: dict,
        extra: dict | None = None,
    ) -> Path:
        """Write ``state`` (a pytree of arrays) as checkpoint ``step`` of ``stage``.

        Args:
            stage: stage name (``"pce"``, ``"rpp"``, ``"refine"``, ...).
            step: the number of steps (epochs, episodes) done when ``state`` was taken.
            state: pytree of arrays (params, optimizer state, PRNG key data, counters).
            network: JSON-able network config written beside the state.
            extra: JSON-able bookkeeping stored in ``meta.json``.

        Returns:
            The step folder.
        """
        d = _step_dir(self.root, stage, step)
        if (d / "meta.json").exists():
            (d / "meta.json").unlink()
        d.mkdir(parents=True, exist_ok=True)
        ck = self._ckpt()
        ck.save(d / "state", state, force=True)
        ck.wait_until_finished()
        (d / "network.json").write_text(json.dumps(network, indent=2, sort_keys=True))
        meta = {"stage": stage, "step": int(step), "extra": extra or {}}
        tmp = d / "meta.json.tmp"
        tmp.write_text(json.dumps(meta, indent=2, sort_keys=True))
        tmp.replace(d / "meta.json")
        for old in self.steps(stage)[: -self.keep] if self.keep > 0 else []:
            shutil.rmtree(_step_dir(self.root, stage, old), ignore_errors=True)
        return d

    def restore(
        self, stage: str, target: Any, step: int | None = None
    ) -> tuple[Any, int, dict, dict]:
        """Read a checkpoint of ``stage`` into the structure of ``target``.

        Args:
            stage: stage name.
            target: a pytree with the same structure, shapes and dtypes as the saved state.
            step: which step (default: the latest complete one).

        Returns:
            (state, step, network config, extra).

        Raises:
            MissingCheckpoint: no complete checkpoint of ``stage`` (or not that step).
        """
        if step is None:
            step = self.latest_step(stage)
            if step is None:
                raise MissingCheckpoint(f"{self.root / stage}: no complete checkpoint")
        d = _step_dir(self.root, stage, step)
        if not (d / "meta.json").is_file():
            raise MissingCheckpoint(
                f"{d}: no complete checkpoint (valid steps: {self.steps(stage)})"
            )
        import jax

        abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), target)
        try:
            state = self._ckpt().restore(d / "state", abstract)
        except (ValueError, KeyError, FileNotFoundError) as e:
            raise MissingCheckpoint(f"{d}: cannot restore ({type(e).__name__}: {e})") from None
        network = json.loads((d / "network.json").read_text())
        meta = json.loads((d / "meta.json").read_text())
        return state, int(step), network, meta.get("extra", {})
