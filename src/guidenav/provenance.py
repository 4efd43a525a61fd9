"""Which code made a figure: the git commit of the running sources, for every results JSON."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from guidenav.errors import GuideNavError


def source_commit() -> dict:
    """The git commit of the guidenav sources that ran, so a JSON says what code made its figures.

    ``dirty`` is True when tracked files differ from that commit (untracked files, such as the
    results being written, do not count). Outside a git checkout, or without git, the commit is
    "unknown" and ``dirty`` None: a stamp, never a reason to fail."""
    here = Path(__file__).resolve().parent

    def git(*argv: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(here), *argv], capture_output=True, text=True, timeout=10, check=True
        )
        return done.stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": commit or "unknown", "dirty": dirty if commit else None}


def write_json(path: str | Path | None, payload: dict[str, Any]) -> None:
    """Write ``payload`` stamped with ``source_commit()``; no path, nothing written; one-line errors."""
    if not path:
        return
    out = Path(path)
    stamped = {**payload, **source_commit()}  # which code made these figures
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(stamped, indent=2) + "\n")
    except OSError as exc:
        raise GuideNavError(f"cannot write {out}: {exc.strerror}") from exc
