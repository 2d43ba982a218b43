"""Off-screen drawing shared by the environments' ``render_mode="rgb_array"``.

Matplotlib is imported lazily and only its object-oriented API with the Agg canvas
is used (never ``pyplot``), so rendering opens no window and keeps no global state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Size in pixels of every rendered picture (width, height).
FRAME_SIZE = (400, 400)
_DPI = 100


def new_figure(size: tuple[int, int] = FRAME_SIZE) -> Figure:
    """A matplotlib figure of ``size`` pixels attached to an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] / _DPI, size[1] / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def figure_to_rgb(fig: Figure) -> np.ndarray:
    """Draw ``fig`` and return its pixels as an ``(height, width, 3)`` uint8 array."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]  # the Agg canvas of new_figure() has it
    return np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)


def check_render_mode(render_mode: str | None, allowed: list[str]) -> str | None:
    """Validate an environment's ``render_mode`` constructor argument."""
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode must be None or one of {allowed}, got {render_mode!r}")
    return render_mode
