"""Files that are always whole: the old version or the new one, never half of either.

A checkpoint or model file is written to a temporary name next to its path (naming the writer's
process) and renamed over it, so a crash during a save leaves the previous file whole; the
temporary files of writers that were killed mid-write are removed the next time the path is
written or loaded.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["atomic_write", "remove_stale_temp_files", "temp_path"]


def temp_path(path: Path, pid: int) -> Path:
    """The file :func:`atomic_write` writes ``path`` to in process ``pid`` before renaming it."""
    return path.with_name(f".{path.name}.tmp-{pid}")


def remove_stale_temp_files(path: Path) -> None:
    """Remove the temporary files of ``path`` whose writer was killed mid-write (SIGKILL, power loss).

    A temporary file names its writer's pid (:func:`temp_path`); one whose process is no longer
    running is removed, one of a running process (another writer, or a pid reused) stays. Only on
    POSIX, where ``os.kill(pid, 0)`` tests a pid without sending a signal.
    """
    if os.name != "posix" or not path.parent.is_dir():
        return
    prefix = temp_path(path, 0).name[:-1]
    for tmp in path.parent.iterdir():
        pid = tmp.name.removeprefix(prefix)
        if pid == tmp.name or not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except OSError:  # PermissionError: the process runs, as another user
            pass


def atomic_write(path: Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` so that ``path`` is always the old or the new file, whole (and remove
    the temporary files that killed writers left, see :func:`remove_stale_temp_files`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(path)
    tmp = temp_path(path, os.getpid())
    try:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    try:  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
