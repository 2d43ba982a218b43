"""The package's own errors: a user's mistake, reported in one line by the command line.

Each is a ``ValueError`` (what the code raised before they had names), so ``except ValueError``
still catches them. ``sb3-kwta`` and ``python -m sb3_kwta.zoo`` print ``error: <message>`` and exit
with status 2 for these and for path problems (a missing file, a file where a folder is needed);
``--debug`` or ``SB3_KWTA_DEBUG=1`` shows the traceback instead.
"""

from __future__ import annotations

__all__ = ["ConfigError", "ExpressionError", "ModelFileError", "UserError", "one_line"]


class UserError(ValueError):
    """Something the user gave (a value, a file, a folder) that the package cannot use."""


class ConfigError(UserError):
    """A mistake in a run's configuration: unknown env, algo, net or key, a bad value."""


class ExpressionError(ConfigError):
    """A zoo-style value string that is not one of the allowed expressions (:mod:`sb3_kwta.expressions`)."""


class ModelFileError(UserError):
    """A file that is not a model this package can read (truncated, foreign, or needs unpickling)."""


def one_line(exc: BaseException) -> str:
    """An error as the command line prints it: its message's first line, with the file for OS errors."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
