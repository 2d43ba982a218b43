"""rl_zoo3's scripts on a machine without a display or pygame, and ``record_training`` with SARSA.

:mod:`sb3_kwta.zoo` runs rl_zoo3's own scripts; these helpers adapt what those scripts assume
of the machine: a plot script's ``plt.show()`` saves its figures where no display is
(:func:`figures_saved_when_headless`), a video of one of Gymnasium's pygame-drawn tasks needs
pygame (:func:`draws_with_pygame`), and ``record_training`` starts this package's
``record_video`` (:func:`record_video_through_sb3_kwta`), which knows SARSA.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

PYGAME_PACKAGES = ("gymnasium.envs.classic_control", "gymnasium.envs.toy_text", "gymnasium.envs.box2d")


def draws_with_pygame(env_id: str) -> bool:
    """Whether ``env_id`` is one of Gymnasium's tasks that need pygame to draw, and pygame is missing."""
    if importlib.util.find_spec("pygame") is not None:
        return False
    import gymnasium as gym

    try:
        entry_point = gym.spec(env_id).entry_point
    except gym.error.Error:
        return False  # an unknown env: rl_zoo3 says so
    return isinstance(entry_point, str) and entry_point.startswith(PYGAME_PACKAGES)


#: rl_zoo3's scripts that end in ``plt.show()``
PLOT_COMMANDS = ("plot_train", "plot_from_file", "all_plots")


@contextmanager
def figures_saved_when_headless(command: str, folder: str) -> Iterator[None]:
    """On a machine without a display rl_zoo3's plots ``plt.show()`` to nothing: save each open
    figure as ``<folder>/<command>_<k>.png`` instead, and say where."""
    if command not in PLOT_COMMANDS or os.environ.get("DISPLAY") or os.environ.get("MPLBACKEND"):
        yield
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    original = plt.show
    saved: list[Path] = []

    def show(*args: Any, **kwargs: Any) -> None:
        for number in plt.get_fignums():
            path = Path(folder) / f"{command}_{len(saved) + 1}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            plt.figure(number).savefig(path)
            saved.append(path)
        plt.close("all")

    plt.show = show  # type: ignore[assignment]
    try:
        yield
    finally:
        plt.show = original  # type: ignore[assignment]
        if saved:
            print(f"sb3_kwta.zoo: no display, so the figures were saved: {', '.join(map(str, saved))}")


@contextmanager
def record_video_through_sb3_kwta() -> Iterator[None]:
    """record_training starts ``python -m rl_zoo3.record_video`` per model, which knows no SARSA:
    start ``python -m sb3_kwta.zoo record_video`` (this interpreter) instead."""
    original = subprocess.call

    def call(command: Any, *args: Any, **kwargs: Any) -> int:
        if isinstance(command, list) and command[1:3] == ["-m", "rl_zoo3.record_video"]:
            command = [sys.executable, "-m", "sb3_kwta.zoo", "record_video", *command[3:]]
        return original(command, *args, **kwargs)

    subprocess.call = call  # type: ignore[assignment]
    try:
        yield
    finally:
        subprocess.call = original  # type: ignore[assignment]
