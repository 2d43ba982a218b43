"""Is a path a readable SB3 model file? One check shared by ``SARSA.load`` and :mod:`sb3_kwta.checkpoint`.

It sits in its own module, importing only :mod:`sb3_kwta.errors`, so that :mod:`sb3_kwta.sarsa`
and :mod:`sb3_kwta.checkpoint` (which imports ``sarsa``) both use it without an import
circle.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

from sb3_kwta.errors import ModelFileError

__all__ = ["POLICY_ENTRY", "check_model_file"]

#: The entry of an SB3 model zip that holds the policy's tensors.
POLICY_ENTRY = "policy.pth"


def _ends_with_end_of_archive(path: Path) -> bool:
    """Whether the file's last 22 bytes are a zip end record (SB3 and this module write no comment)."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 22:
            return False
        f.seek(-22, os.SEEK_END)
        return f.read(4) == b"PK\x05\x06"


def _starts_like_a_zip(path: Path) -> bool:
    """Whether the file begins with a zip local-file header (the cut-off start of an archive)."""
    with open(path, "rb") as f:
        return f.read(4) == b"PK\x03\x04"


def check_model_file(path: str | os.PathLike) -> Path:
    """Raise a clear error unless ``path`` is a readable SB3 model zip; return it as a ``Path``.

    :param path: the file (``.zip`` may be left off, as with SB3's ``load``)
    :raises FileNotFoundError: no such file
    :raises ModelFileError: (a ``ValueError``) the file is not a zip archive, is truncated or damaged, or
        lacks the entries of a model (``data``, ``policy.pth``)
    """
    path = Path(path)
    if not path.is_file() and path.suffix != ".zip" and path.with_suffix(path.suffix + ".zip").is_file():
        path = path.with_suffix(path.suffix + ".zip")
    if not path.exists():
        raise FileNotFoundError(f"no model file at {str(path)!r}")
    if not path.is_file():
        raise ModelFileError(f"{str(path)!r} is not a file (a model is one .zip file)")
    truncated = ModelFileError(
        f"{str(path)!r} is not a model file: truncated or damaged (the file does not end with a zip "
        "end-of-archive record)"
    )
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, OSError) as e:
        if _starts_like_a_zip(path) and not _ends_with_end_of_archive(path):
            raise truncated from e
        raise ModelFileError(
            f"{str(path)!r} is not a model file: not a valid zip archive (truncated or damaged?): {e}"
        ) from e
    if bad is not None:
        raise ModelFileError(f"{str(path)!r} is damaged: the entry {bad!r} fails its CRC check")
    missing = {"data", POLICY_ENTRY} - names
    if missing and not _ends_with_end_of_archive(path):
        # zipfile found the end record of a zip inside the file (torch's .pth files are zips)
        raise truncated
    if missing:
        raise ModelFileError(
            f"{str(path)!r} is a zip archive but not a saved model: it lacks {sorted(missing)} "
            "(a model saved by SARSA.save / save_model / save_checkpoint has 'data' and 'policy.pth')"
        )
    return path
