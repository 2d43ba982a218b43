"""The authors' 2015 code, difference by difference: each way it departs from the paper's text
as hyperparameter overrides of the puddle-world SARSA entry (:data:`DIFFERENCES`), and the named
sets of them (:data:`PRESETS`). :func:`sb3_kwta.paper.run_config.resolve_config` applies them;
the ablation study (:mod:`sb3_kwta.paper.ablation`) measures them.
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import dataclass
from typing import Any

from sb3_kwta.errors import ConfigError

#: The paper's puddle-world epsilon callback and stopping rule as entry items (the defaults).
_PAPER_STOP = {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.01, "max_episodes": 44100}}


@dataclass(frozen=True)
class Difference:
    """One way the authors' 2015 Matlab code (root-master/td-sparse at a70aebe) differs from
    the paper's text, as hyperparameter overrides of the puddle-world SARSA entry.

    :param description: what the code does, in a few words
    :param nets: the networks it changes (on the others it is the default: no run differs)
    :param hyperparams: overrides as :func:`~sb3_kwta.paper.run_config.resolve_config` takes them; ``policy_kwargs``
        is a dict merged with the other differences'
    :param needs: a ``KWTAPolicy`` argument the option needs (``None``: none)
    """

    description: str
    nets: tuple[str, ...]
    hyperparams: dict[str, Any]
    needs: str | None = None


#: Every difference of the code the ablation study measures, each alone an option whose
#: default is the paper's value. ``epsilon_authors`` and ``epsilon_floor`` replace the same
#: callback and are never combined.
DIFFERENCES: dict[str, Difference] = {
    "epsilon_authors": Difference(
        "epsilon by the code's rule: after episode 500, x0.999 on success while the signed running mean of "
        "delta over all steps is within 0.2, else x1.01, in [0.001, 0.1] (AuthorsPuddleWorldEpsilon)",
        ("linear", "regular", "kwta"),
        {"callback": [{"sb3_kwta.paper.callbacks.AuthorsPuddleWorldEpsilon": {}}, _PAPER_STOP]},
    ),
    "epsilon_floor": Difference(
        "the paper's epsilon rule with the code's floor 0.001 (PuddleWorldEpsilon(floor=0.001))",
        ("linear", "regular", "kwta"),
        {
            "callback": [
                {
                    "sb3_kwta.callbacks.PuddleWorldEpsilon": {
                        "initial_epsilon": 0.1,
                        "td_threshold": 0.2,
                        "decay": 0.999,
                        "floor": 0.001,
                    }
                },
                _PAPER_STOP,
            ]
        },
    ),
    "no_bias": Difference(
        "no hidden and no output biases (the code zeroes them after every update of kWTA and Regular)",
        ("regular", "kwta"),
        {"policy_kwargs": {"bias": False}},
        needs="bias",
    ),
    "q_code": Difference(
        "kWTA inhibition b = eta_(k+1) + 0.25 (eta_k - eta_(k+1)), i.e. q = 0.75 in the paper's formula",
        ("kwta",),
        {"policy_kwargs": {"q": 0.75}},
    ),
    "zero_losers": Difference(
        "winners-only kWTA (losers' activity and gradient zero; the code's 'kwtaNN' scoring pass, not the "
        "variant its 2015 results script scores)",
        ("kwta",),
        {"policy_kwargs": {"zero_losers": True}},
    ),
    "carry_forward": Difference(
        "the code's loop: q(s', .) and the activity of s' carried from the pass before the update",
        ("linear", "regular", "kwta"),
        {"carry_forward": True},
    ),
}

#: Named sets of differences. ``authors2015``: the variant the code's 2015 results script
#: (``Results_4_26_2015.m``) scores, "allHiddenUnitsForwardAndAllGetErrorsShunt1": graded losers
#: that all get errors (so no ``zero_losers``), shunt 1, q = 0.75, no biases, the code's epsilon
#: rule and loop. Not reproduced: 221 hidden units (k = 22 either way) and 79 moves per training
#: episode (``ts < 80``) instead of 220 and T = 80.
PRESETS: dict[str, tuple[str, ...]] = {
    "authors2015": ("epsilon_authors", "no_bias", "q_code", "carry_forward"),
}


def check_differences(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The names, checked: known, no repeats, at most one epsilon rule; in :data:`DIFFERENCES` order."""
    unknown = sorted(set(names) - set(DIFFERENCES))
    if unknown:
        raise ConfigError(f"unknown difference(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(DIFFERENCES)}")
    if {"epsilon_authors", "epsilon_floor"} <= set(names):
        raise ConfigError("differences 'epsilon_authors' and 'epsilon_floor' both set the epsilon rule; choose one")
    return tuple(n for n in DIFFERENCES if n in names)


def effective_differences(names: tuple[str, ...] | list[str], net: str) -> tuple[str, ...]:
    """The differences among ``names`` that change network ``net`` (the others are its defaults)."""
    return tuple(n for n in check_differences(names) if net in DIFFERENCES[n].nets)


def difference_hyperparams(names: tuple[str, ...] | list[str], net: str) -> dict[str, Any]:
    """Overrides for :func:`~sb3_kwta.paper.run_config.resolve_config` that switch on ``names`` for ``net``.

    :raises ConfigError: if an option needs a ``KWTAPolicy`` argument this version lacks
    """
    from sb3_kwta.paper.run_config import kwargs_to_str
    from sb3_kwta.policies import KWTAPolicy

    params = inspect.signature(KWTAPolicy.__init__).parameters
    out: dict[str, Any] = {}
    policy_kwargs: dict[str, Any] = {}
    for name in effective_differences(names, net):
        diff = DIFFERENCES[name]
        if diff.needs and diff.needs not in params:
            raise ConfigError(f"difference {name!r} needs KWTAPolicy({diff.needs}=...), which this version lacks")
        for key, value in copy.deepcopy(diff.hyperparams).items():
            if key == "policy_kwargs":
                policy_kwargs.update(value)
            else:
                out[key] = value
    if policy_kwargs:
        out["policy_kwargs"] = kwargs_to_str(policy_kwargs)
    return out


def preset_hyperparams(preset: str, net: str) -> dict[str, Any]:
    """Overrides of a named preset (:data:`PRESETS`) for ``net``."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; allowed: {', '.join(PRESETS)}")
    return difference_hyperparams(PRESETS[preset], net)
