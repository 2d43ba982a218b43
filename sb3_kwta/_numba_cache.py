"""Keep numba's on-disk cache of this package's compiled functions in step with the sources.

numba checks a cached function against its own source file only. The compiled engine's loop
inlines functions of other modules (the envs' dynamics, the population code, kWTA), so after an
edit of, say, ``kwta.py`` the cache of ``engine.py`` would still hold the old kWTA. At import,
:func:`drop_stale_caches` hashes all of the package's sources and deletes the package's numba
cache files (``__pycache__/*.nbi``, ``*.nbc``) when the hash differs from the one they were made
with. Reading the sources costs a few milliseconds; an installed wheel never changes, so there
this runs once.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = PACKAGE / "__pycache__" / "numba-sources.sha256"


def _sources(package: Path) -> list[Path]:
    """The package's ``.py`` files (``__pycache__``, with its many cache files, is not walked)."""
    found = []
    for folder, subfolders, files in os.walk(package):
        subfolders[:] = [d for d in subfolders if d != "__pycache__"]
        found += [Path(folder) / f for f in files if f.endswith(".py")]
    return sorted(found)


def sources_digest(package: Path = PACKAGE) -> str:
    digest = hashlib.sha256()
    for path in _sources(package):
        digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def drop_stale_caches(package: Path = PACKAGE, stamp: Path = STAMP) -> bool:
    """Delete the package's numba cache files if the sources changed since they were made.

    :return: whether caches were dropped
    """
    digest = sources_digest(package)
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    for folder in {p.parent for p in _sources(package)}:
        for cached in (folder / "__pycache__").glob("*.nb[ic]"):
            cached.unlink(missing_ok=True)
    try:
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # a read-only install: numba then caches elsewhere, keyed by the files it checks
        pass
    return True
