"""The compiled functions of the envs, called from Python."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def python(function: Any) -> Callable[..., Any]:
    """The Python code of a compiled function (``numba``'s ``py_func``; the function itself when
    ``NUMBA_DISABLE_JIT=1``). An env's ``reset()`` draws its start through it: calling the compiled
    function from Python would unbox the env's generator, ~10 us a call, more than the draw."""
    return getattr(function, "py_func", function)
