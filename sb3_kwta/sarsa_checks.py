"""SARSA's settings, checked at construction: each bad one is a ``ConfigError`` (or, for a space
SARSA cannot act in, a ``SpaceError``) naming the parameter and what is allowed, before anything
trains."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_kwta.errors import ConfigError, SpaceError

if TYPE_CHECKING:
    from sb3_kwta.sarsa import SARSA

GRADIENT_MODES = ("auto", "closed_form", "autograd")
TRACE_TYPES = ("accumulating", "replacing")
#: ``SARSA(learning_rate=None)``: alpha by the input code and network. On a one-hot code the Linear
#: network is tabular SARSA, whose step size is 0.3 (chosen from ``benchmarks/defaults.py``); a
#: hidden layer on the same code takes the paper's puddle-world alpha, as on every other code: at the
#: tabular 0.3 kWTA diverged in every run of ``benchmarks/defaults.py``'s discrete tasks and Regular in
#: 13 of 20; at 0.005 neither diverges (nor learns much at those budgets: rows ``kwta-net``,
#: ``regular-net``).
DEFAULT_LEARNING_RATES = {"gaussian": 0.005, "one_hot": 0.3, "one_hot_hidden_layer": 0.005}
ENGINES = ("auto", "python", "compiled")


def check_args(
    learning_rate: float | Schedule | None,
    gamma: float,
    initial_eps: float,
    final_eps: float,
    fraction: float,
    gradient: str,
    engine: str,
    trace_lambda: float,
    trace_type: str,
) -> None:
    """The constructor's numbers and choices (``learning_rate`` ... ``trace_type``)."""
    if (
        learning_rate is not None
        and not callable(learning_rate)
        and not (isinstance(learning_rate, (int, float)) and learning_rate > 0)
    ):
        raise ConfigError(f"learning_rate must be a float > 0 or a schedule, got {learning_rate!r}")
    for name, value in (
        ("gamma", gamma),
        ("exploration_initial_eps", initial_eps),
        ("exploration_final_eps", final_eps),
        ("exploration_fraction", fraction),
    ):
        if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool):
            raise ConfigError(f"{name} must be a number in [0, 1], got {value!r}")
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"{name} must lie in [0, 1], got {value!r}")
    if gradient not in GRADIENT_MODES:
        raise ConfigError(f"gradient must be one of {GRADIENT_MODES}, got {gradient!r}")
    if engine not in ENGINES:
        raise ConfigError(f"engine must be one of {ENGINES}, got {engine!r}")
    if not (isinstance(trace_lambda, (int, float)) and 0.0 <= trace_lambda <= 1.0):
        raise ConfigError(f"trace_lambda must lie in [0, 1], got {trace_lambda!r}")
    if trace_type not in TRACE_TYPES:
        raise ConfigError(f"trace_type must be one of {TRACE_TYPES}, got {trace_type!r}")


def check_action_space(action_space: Any) -> None:
    """A ``Discrete`` action space that starts at 0 (SB3's algorithms act ``0 .. n-1``)."""
    if not isinstance(action_space, spaces.Discrete):
        raise SpaceError(f"SARSA needs a gymnasium.spaces.Discrete action space, got {action_space!r}")
    if int(action_space.start) != 0:
        # SB3's algorithms act 0 .. n-1 (its env checker warns about a non-zero start)
        raise SpaceError(
            f"SARSA acts 0 .. n-1, as SB3's algorithms do, so it needs a Discrete action space that starts at 0; "
            f"got {action_space!r} (wrap the env to shift its actions)"
        )


def check_update_settings(model: SARSA) -> None:
    """What the update's options need of the policy once it is built: the closed-form update for
    ``gradient='closed_form'``, ``carry_forward``, ``normalize_step`` and SARSA(lambda); traces
    without ``carry_forward``; replacing traces on binary features."""
    if model.gradient == "closed_form" and not model.closed_form_available():
        raise ConfigError(
            "gradient='closed_form' needs a KWTAPolicy on the CPU with plain SGD (no momentum, no "
            f"weight decay); got policy {type(model.policy).__name__} on {model.device} with optimizer "
            f"{type(model.policy.optimizer).__name__} (use gradient='auto' or 'autograd')"
        )
    if model.carry_forward and (model.gradient == "autograd" or not model.closed_form_available()):
        raise ConfigError(
            "carry_forward=True needs the closed-form update (gradient='auto' or 'closed_form' with a "
            "KWTAPolicy on the CPU and plain SGD)"
        )
    if model.normalize_step and (model.gradient == "autograd" or not model.closed_form_available()):
        raise ConfigError(
            "normalize_step=True needs the closed-form update (gradient='auto' or 'closed_form' with a "
            "KWTAPolicy on the CPU and plain SGD)"
        )
    if model.trace_lambda == 0.0:
        return
    if model.gradient == "autograd" or not model.closed_form_available():
        raise ConfigError(
            "trace_lambda > 0 needs the closed-form update (gradient='auto' or 'closed_form' with a "
            "KWTAPolicy on the CPU and plain SGD)"
        )
    if model.carry_forward:
        raise ConfigError("trace_lambda > 0 cannot be combined with carry_forward=True (the authors' one-pass loop)")
    if model.trace_type == "replacing" and (
        model.policy.net != "linear" or model.policy.extractor.encoder.active_units is None
    ):
        raise ConfigError(
            "trace_type='replacing' needs net='linear' on a one-hot or tile code (binary features); got "
            f"net={model.policy.net!r} on the {model.policy.extractor.encoder.code} code: use 'accumulating'"
        )
