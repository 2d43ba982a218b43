"""SB3 callbacks over the compiled engine's stretches: which it can serve, and their counters.

The compiled engine (:mod:`sb3_kwta.engine`) runs many steps of Algorithm 1 without returning
to Python, so the callbacks' ``on_step`` is called only at the steps where one of them may
act: every step on which an episode ends, and the steps they ask for. This module is the one
place that knows how:

- :func:`step_level_callback` finds a callback that may act at any step (the compiled engine
  then cannot run): a callback serves a compiled run when it says it acts only at episode ends
  (``episode_level = True``), when it is one of SB3's callbacks on a schedule the engine can
  foresee, or when it says how many calls it can skip (``steps_to_next_call()``);
- :func:`calls_until_needed` is the length of the next stretch: the fewest ``on_step`` calls
  until some callback in the tree needs one; :func:`acts_on_episode_ends` says whether a stretch
  may go on through episode ends (then ``learn()`` books them afterwards);
- :func:`skip_calls` advances every callback's ``n_calls`` (and the progress bar) over the
  steps of a stretch it was not called at, so that each callback sees the counters it would
  have seen if called at every step.
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ConvertCallback,
    EvalCallback,
    EveryNTimesteps,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
)

#: SB3's callbacks that act on a schedule the compiled engine can foresee (these classes
#: exactly: a subclass may act at any step). Their child callbacks (``callback_on_new_best``,
#: ``callback_after_eval``, ``EveryNTimesteps``'s) run inside their parent's ``on_step``.
SCHEDULED_SB3_CALLBACKS = (EvalCallback, CheckpointCallback, EveryNTimesteps)


def step_level_callback(callback: BaseCallback) -> BaseCallback | None:
    """The first callback in the tree that is neither episode-level nor on a schedule the
    compiled engine foresees (see ``SARSA(engine=...)``), or ``None``."""
    if isinstance(callback, CallbackList):
        if type(callback) is not CallbackList and not getattr(callback, "episode_level", False):
            return callback
        return next((cb for cb in map(step_level_callback, callback.callbacks) if cb is not None), None)
    if isinstance(callback, (ProgressBarCallback, StopTrainingOnMaxEpisodes)) or getattr(
        callback, "episode_level", False
    ):
        return None
    if type(callback) in SCHEDULED_SB3_CALLBACKS:
        return None
    if isinstance(callback, ConvertCallback) and callback.callback is None:  # learn(callback=None)
        return None
    return callback


def acts_on_episode_ends(callback: BaseCallback) -> bool:
    """Whether some callback in the tree may act at an episode's end (or at its rollout's end or
    start), so that a compiled stretch must return at each one. Not: ``learn(callback=None)``'s
    empty callback, the progress bar, and SB3's callbacks on a schedule of calls or timesteps
    (:data:`SCHEDULED_SB3_CALLBACKS`, these classes exactly, whose children run inside their
    ``on_step``); any other callback may (an episode-level one does by its nature)."""
    if type(callback) is CallbackList:
        return any(acts_on_episode_ends(cb) for cb in callback.callbacks)
    if type(callback) is ConvertCallback:
        return callback.callback is not None
    return type(callback) not in (ProgressBarCallback, *SCHEDULED_SB3_CALLBACKS)


def sb3_calls_to_next_event(callback: BaseCallback) -> int | None:
    """``on_step`` calls until one of SB3's scheduled callbacks acts (``None``: never).

    ``EvalCallback`` and ``CheckpointCallback`` act on the call where ``n_calls`` (incremented
    first) is a multiple of their frequency; ``EveryNTimesteps`` on the first call after which
    ``num_timesteps`` is at least ``n_steps`` past its last trigger (``n_envs`` steps a call).
    """
    if type(callback) is EvalCallback or type(callback) is CheckpointCallback:
        every = callback.eval_freq if type(callback) is EvalCallback else callback.save_freq  # type: ignore[union-attr]  # the type test picks the attribute
        return every - callback.n_calls % every if every > 0 else None
    if type(callback) is EveryNTimesteps:
        model = callback.model
        missing = callback.n_steps - (model.num_timesteps - callback.last_time_trigger)
        return max(1, -(-missing // model.n_envs))
    return None


def calls_until_needed(callback: BaseCallback) -> int | None:
    """Fewest ``on_step`` calls until some callback needs one (``steps_to_next_call()``), else ``None``."""
    own = getattr(callback, "steps_to_next_call", None)
    needs = [own()] if own is not None else [sb3_calls_to_next_event(callback)]
    needs += [calls_until_needed(cb) for cb in getattr(callback, "callbacks", ())]
    needs = [n for n in needs if n is not None]
    return min(needs) if needs else None  # type: ignore[type-var]  # the Nones are filtered out just above


def skip_calls(callback: BaseCallback, n_calls: int, n_envs: int) -> None:
    """Advance every callback's ``n_calls`` over ``n_calls`` steps it was not called at (the
    compiled engine's), as calling ``on_step`` at each would have; the progress bar moves too."""
    callback.n_calls += n_calls
    if isinstance(callback, ProgressBarCallback):
        callback.pbar.update(n_calls * n_envs)
    for child in getattr(callback, "callbacks", ()):
        skip_calls(child, n_calls, n_envs)
