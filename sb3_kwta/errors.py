"""The package's own errors: a user's mistake, reported in one line by the command line.

Each is a ``ValueError`` (what the code raised before they had names), so ``except ValueError``
still catches them. ``sb3-kwta`` and ``python -m sb3_kwta.zoo`` print ``error: <message>`` and exit
with status 2 for these and for path problems (a missing file, a file where a folder is needed);
``--debug`` or ``SB3_KWTA_DEBUG=1`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import NoReturn

__all__ = [
    "ConfigError",
    "DivergenceError",
    "SpaceError",
    "ExpressionError",
    "ModelFileError",
    "OneLineArgumentParser",
    "UserError",
    "debug_requested",
    "one_line",
]


def debug_requested() -> bool:
    """Whether ``SB3_KWTA_DEBUG`` asks for tracebacks instead of one-line errors (set, and not ``0``)."""
    return os.environ.get("SB3_KWTA_DEBUG", "") not in ("", "0")


class UserError(ValueError):
    """Something the user gave (a value, a file, a folder) that the package cannot use."""


class ConfigError(UserError):
    """A mistake in a run's configuration: unknown env, algo, net or key, a bad value."""


class ExpressionError(ConfigError):
    """A zoo-style value string that is not one of the allowed expressions (:mod:`sb3_kwta.expressions`)."""


class ModelFileError(UserError):
    """A file that is not a model this package can read (truncated, foreign, or needs unpickling)."""


def one_line(exc: BaseException) -> str:
    """An error as the command line prints it: its message's first line, with the file for OS errors (the
    file in the way where a folder is needed), and the line and column for YAML syntax errors."""
    if isinstance(exc, (FileExistsError, NotADirectoryError)) and exc.filename is not None:
        # a folder asked for (--out, -f) where a file is: name the file
        path = Path(exc.filename)
        file = next((p for p in (path, *path.parents) if p.is_file()), None)
        if file is not None:
            return f"{file} is a file where a folder is needed" + (f" (for {path})" if file != path else "")
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None)
    if mark is not None and problem:  # PyYAML's syntax errors: four lines, the problem on the third
        context = getattr(exc, "context", None)
        return f"{context + ': ' if context else ''}{problem} (line {mark.line + 1}, column {mark.column + 1})"
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


class OneLineArgumentParser(argparse.ArgumentParser):
    """``argparse``'s parser whose usage errors are one line, as the package's own errors: the message
    (naming the option and what it allows) and where the options are listed, with status 2 (argparse
    prints its whole usage first, 10-40 lines for the zoo's scripts). Its subparsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        """Exit with status 2 after one line on stderr: ``<prog>: error: <message> (<prog> --help lists ...)``.

        :param message: argparse's message (``argument --seeds: expected an integer >= 1, got 0``)
        """
        self.exit(2, f"{self.prog}: error: {message} ({self.prog} --help lists the options)\n")


class DivergenceError(RuntimeError, ValueError):
    """A Q value or TD error became NaN or infinite during training.

    A ``RuntimeError``, and also a ``ValueError`` so that the RL Zoo's Optuna objective, which
    prunes a trial on ``ValueError``/``AssertionError`` (as SB3 raises for NaN values), prunes
    a diverging trial and reports it instead of ending the whole study.
    """


class SpaceError(UserError, AssertionError):
    """The env's observation or action space is not one SARSA can use.

    A ``ValueError`` with a message that says what is needed, and also an ``AssertionError``,
    which is what SB3's own algorithms raise for an unsupported action space
    (``supported_action_spaces``), so code written against SB3 catches it as it would there.
    """
