"""Which code made a result: the package's version and, in a git checkout, its commit.

Every run's ``summary.json`` and ``result.json`` carry :func:`code_provenance` under ``"code"``,
so a committed result can be traced to the code that computed it (and a result made from
uncommitted changes says so).
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["code_provenance"]

_PACKAGE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=1)
def code_provenance() -> dict[str, Any]:
    """``{"version", "commit", "dirty"}``: ``commit`` is the git commit of the package's checkout
    (None outside one), ``dirty`` whether the package's sources differ from it."""
    from sb3_kwta import __version__

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(_PACKAGE), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--", ".") if commit else None
    return {
        "version": __version__,
        "commit": commit,
        "dirty": bool(status) if commit else None,
    }
