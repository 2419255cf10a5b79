"""Reading the project's JSON files with one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

from mjx_reorient.errors import ReorientError

__all__ = ["read_json"]


def read_json(path: str | Path, what: str, error: type[ReorientError]):
    """Parse the JSON file ``path``.

    Args:
        path: the file.
        what: what the file is, for messages ("problem file", "plan file").
        error: the project error raised on failure.

    Raises:
        error: one line, when the file cannot be read or is not valid JSON.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise error(f"cannot read {what} {path}: {e.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
