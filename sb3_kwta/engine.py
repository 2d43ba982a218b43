"""SARSA's two engines: the same steps of Algorithm 1, in Python or compiled.

:meth:`sb3_kwta.SARSA.learn` chooses one engine (:func:`choose_engine`) and calls its
``run`` in a loop; each call takes one or more steps and returns the last one as a
:class:`Step`, which ``learn()`` finishes the same way for both (episode ends, first actions,
epsilon schedule, callbacks, logs: :meth:`SARSA._finish_step`).

- :class:`PythonEngine`, the reference: one step for every env per call, written out as
  Algorithm 1 reads: step the envs, one forward pass on ``[s; s']``, draw ``a'``, form
  ``delta``, update (the closed-form kernels of :mod:`sb3_kwta.policies`, or torch's autograd
  for any other policy or optimizer).
- :class:`CompiledEngine`: the same step compiled with numba (:func:`run_steps`), repeated
  until an episode ends (or a step limit), so ``learn()`` returns to Python once per episode
  instead of once per step; when no callback acts on episode ends, the stretch goes on through
  them up to the episode of the next log (it resets the envs and draws the first actions
  itself, and ``learn()`` books those episodes: :meth:`SARSA._book_passed_episodes`). With the
  paper's small networks the interpreter costs more than the arithmetic. Which callbacks it
  can serve and how their counters follow the steps it does not call them at:
  :mod:`sb3_kwta.engine_callbacks`.

Nothing in the compiled engine is a second copy of the paper's equations: the envs are
stepped by :func:`sb3_kwta.envs.array_vec_env.step_env` (the array VecEnv's own step, which calls
each task's compiled dynamics), the network by :func:`sb3_kwta.q_kernels.forward_into`,
:func:`sb3_kwta.q_kernels.td_update_into` and :func:`sb3_kwta.q_kernels.td_update_carrying` (the
closed-form path's kernels, which call the encoder's and kWTA's compiled arithmetic; the last one
is the update of Regular and kWTA that also gives the pass on s' at the new weights,
:func:`carries_pass`). The random draws use the algorithm's own
``numpy.random.Generator`` (numba shares its state), in the order of
:meth:`SARSA._epsilon_greedy`, so both engines draw the same numbers.

A compiled stretch stops after the update of a step on which an episode ended (unless it may go
on through it), after ``max_steps`` steps, at ``total_timesteps``, or before the update of a step
whose TD error is not finite.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numba
import numpy as np
import torch as th
from numba import typed
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import (
    update_learning_rate,
)

from sb3_kwta.engine_callbacks import step_level_callback
from sb3_kwta.engine_loops import (
    DIVERGED,
    EP_STEP,
    N_EPISODE_COLUMNS,
    RUNNING_ENGINES,
    Buffers,
    run_generic_steps,
    run_steps,
    schedule_params,
)
from sb3_kwta.envs.vec_env import VEC_ENVS, ArrayVecEnv
from sb3_kwta.errors import ConfigError
from sb3_kwta.q_kernels import (
    LINEAR_NET,
    ClosedFormNet,
    HiddenCache,
)


def td_target_observations(new_obs: Any, dones: np.ndarray, infos: list[dict[str, Any]]) -> tuple[Any, np.ndarray]:
    """s' of each env's TD target and whether its episode terminated, from a ``VecEnv.step``:
    the observation it returns, or where an episode ended the true final observation
    (``terminal_observation``); terminated unless the time limit truncated it (a truncated step
    still bootstraps). The one place of this rule for both engines that step a VecEnv."""
    terminated = np.zeros(len(dones), dtype=bool)
    if not dones.any():
        return new_obs, terminated
    next_obs = new_obs.copy()
    for i in np.flatnonzero(dones):
        next_obs[i] = infos[i]["terminal_observation"]
        terminated[i] = not infos[i].get("TimeLimit.truncated", False)
    return next_obs, terminated


def carries_pass(model: Any, net: ClosedFormNet | None) -> bool:
    """Whether the update of a step also gives the pass on s' at the new weights, kept for the
    next step's q(s, .): with the closed-form update of a network with a hidden layer, without
    traces or ``carry_forward``. Then the hidden net inputs of s' follow from the rank-one
    update (:func:`sb3_kwta.q_kernels.td_update_carrying`) instead of a second pass over W1,
    in both engines (their floats agree exactly)."""
    return net is not None and net.kind != LINEAR_NET and model._traces is None and not model.carry_forward


class Step(NamedTuple):
    """One step of Algorithm 1 for every env, up to and including the update, as ``learn()``
    hands it to ``SARSA._finish_step`` (the last step of a stretch for the compiled engine)."""

    obs: np.ndarray  #: s
    actions: np.ndarray  #: a
    new_obs: np.ndarray  #: the next observation as the VecEnv returns it (a reset one where an episode ended)
    rewards: np.ndarray
    dones: np.ndarray
    infos: list[dict[str, Any]]
    td_errors: np.ndarray  #: delta
    next_actions: np.ndarray  #: a' (to be replaced by first actions where an episode ended)
    q_next: np.ndarray  #: q(s', .)
    next_cache: HiddenCache | None  #: the activity of s' (for ``carry_forward``)
    n_steps: int = 1  #: steps this record closes (a compiled stretch: all of its steps)
    #: :func:`carries_pass`: q(s', .) and the activity of s' at the new weights (else None)
    carried: tuple[np.ndarray, HiddenCache] | None = None


#: No step limit from the callbacks.
_UNLIMITED = 2**62
#: Most episode ends one compiled stretch goes on through (the rows of its episode records).
_EPISODE_ROWS = 256
_NO_SCHEDULE = (-1, 0.0, 0.0, 0.0)


def _prepare_kernel(kernel: Any, args: tuple) -> tuple[float, str]:
    """Compile ``kernel`` (:func:`run_steps` or :func:`run_generic_steps`) for these arguments'
    types, or load it from numba's cache; returns the seconds it took and which of the two (or
    "memory": nothing to do)."""
    if not hasattr(kernel, "overloads"):  # NUMBA_DISABLE_JIT=1: a plain Python function
        return 0.0, "memory"
    signature = tuple(numba.typeof(arg) for arg in args)
    if signature in kernel.overloads:
        return 0.0, "memory"
    hits = kernel.stats.cache_hits[signature]
    start = time.perf_counter()
    kernel.compile(signature)
    seconds = time.perf_counter() - start
    return seconds, "cache" if kernel.stats.cache_hits[signature] > hits else "compiled"


class CompiledEngine:
    """The compiled engine of one ``learn()`` call: moves the model's state in and out of
    :func:`run_steps` and finishes the VecEnv's part of the stretch's last step.

    :param model: a ``SARSA`` whose env is an :class:`~sb3_kwta.envs.array_vec_env.ArrayVecEnv`
    :param net: its :class:`~sb3_kwta.q_kernels.ClosedFormNet`
    """

    name = "compiled"
    #: the rewards' type in the buffers: the array VecEnvs' (float32)
    reward_dtype: Any = np.float32

    def __init__(self, model: Any, net: ClosedFormNet) -> None:
        env = model.env
        self.env, self.net = env, net
        self.n_envs = n = env.num_envs
        obs = np.asarray(model._last_obs).reshape(n, -1)  # a discrete observation: one integer per env
        self.buffers = Buffers.allocate(
            n, obs.shape[1], net.n_inputs, net.n_hidden, net.n_actions, obs.dtype, self.reward_dtype
        )
        self.counters = np.zeros(3 + 3 * n)
        self.max_steps = env.max_steps.astype(np.int64) if isinstance(env, ArrayVecEnv) else None
        #: the episodes a stretch went on through (:func:`run_steps`), booked by ``learn()``
        self.episode_records = np.zeros((_EPISODE_ROWS, N_EPISODE_COLUMNS))
        self._generator_lists: dict[str, tuple[tuple[np.random.Generator, ...], typed.List]] = {}

    def _load_state(self, model: Any) -> None:
        """Copy the model's state (observations, actions, carried pass, counters) into the buffers."""
        b, c, n = self.buffers, self.counters, self.n_envs
        b.obs[:], b.actions[:] = np.asarray(model._last_obs).reshape(n, -1), model._last_actions
        c[0], c[1], c[2] = model.num_timesteps, model.exploration_rate, model._carried is not None
        if model._carried is not None:
            q, cache = model._carried
            b.carried_q[:], b.carried_x[:] = q, cache.x
            if cache.h is not None:
                b.carried_h[:] = cache.h
        c[3 : 3 + n], c[3 + n : 3 + 2 * n], c[3 + 2 * n :] = model._ep_abs_td_sum, model._ep_td_sum, model._ep_steps

    def _learning_arguments(self, model: Any, total_timesteps: int) -> tuple:
        """:func:`sarsa_update`'s arguments up to the counters (their types do not depend on the
        model's state, so :meth:`prepare` can use them before the first actions exist)."""
        # read at every stretch: a callback may have replaced a schedule at an episode's end
        lr_params = schedule_params(model.lr_schedule)
        eps_params = _NO_SCHEDULE if model.exploration_schedule is None else schedule_params(model.exploration_schedule)
        if lr_params is None or eps_params is None:
            raise ValueError(
                "a callback replaced the learning-rate or exploration schedule by one the compiled engine cannot "
                "evaluate (only SB3's ConstantSchedule and LinearSchedule); use SARSA(engine='python')"
            )
        settings = (
            float(model.gamma),
            lr_params,
            eps_params,
            bool(model.carry_forward),
            float(total_timesteps),
            model._traces is not None,
            np.float32(model.trace_decay),
            model.trace_type == "replacing",
            bool(model.normalize_step),
            carries_pass(model, self.net),
        )
        traces = self.net.new_traces(0) if model._traces is None else model._traces
        generators = self._typed_generators("agent", (model._rng,))
        return (self.net.arrays, self.net.encoder, self.buffers, traces, generators, settings, self.counters)

    def _typed_generators(self, role: str, generators: tuple[np.random.Generator, ...]) -> typed.List:
        """``generators`` (the agent's or the envs') as a numba typed list, kept while they stay the
        same objects: numba unboxes a generator passed on its own, or in a tuple, at ~10 us a call,
        a typed list at ~1 us."""
        kept = self._generator_lists.get(role)
        if kept is None or kept[0] != generators:
            kept = self._generator_lists[role] = (generators, typed.List(generators))
        return kept[1]

    def _call_arguments(self, model: Any, total_timesteps: int, max_steps: int | None, pass_episodes: int = 0) -> tuple:
        """:func:`run_steps`'s arguments (``pass_episodes``: the episode ends it may go on
        through, none where the VecEnv cannot reset its envs in compiled code)."""
        env: ArrayVecEnv = self.env
        episodes = (env.elapsed_steps, self.max_steps, env.episode_returns)
        limit = _UNLIMITED if max_steps is None else max_steps
        if not env.resets_compiled():
            pass_episodes = 0
        learning = self._learning_arguments(model, total_timesteps)
        starts, env_generators = env.engine_resets()
        generators = self._typed_generators("envs", env_generators)
        return (
            env.engine_arrays(),
            episodes,
            starts,
            generators,
            *learning,
            limit,
            self.episode_records,
            pass_episodes,
        )

    def prepare(self, model: Any) -> tuple[float, str]:
        """Make the kernel ready for this model's argument types, before the first stretch:
        ``(seconds, source)``, source "compiled" (a first run on this machine or after a source
        change), "cache" (loaded from numba's cache) or "memory" (already in this process)."""
        return _prepare_kernel(run_steps, self._call_arguments(model, model._total_timesteps, None))

    def _store_state(self, model: Any, n_steps: int, diverged: bool) -> None:
        """Copy the counters back into the model after a stretch of ``n_steps`` steps (raising
        :class:`~sb3_kwta.DivergenceError` as the Python engine does if its last TD error is not finite)."""
        b, c, n = self.buffers, self.counters, self.n_envs
        model.num_timesteps = int(c[0])
        model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
        model.exploration_rate = float(c[1])
        model._ep_abs_td_sum[:], model._ep_td_sum[:] = c[3 : 3 + n], c[3 + n : 3 + 2 * n]
        model._ep_steps[:] = c[3 + 2 * n :]
        model._n_updates += n_steps - diverged
        if diverged:
            model._raise_divergence(b.td_errors, b.q, model.lr_schedule(model._current_progress_remaining))

    def _step_record(self, model: Any, new_obs: np.ndarray, rewards, dones, infos, n_steps: int) -> Step:
        """The stretch's last step as ``learn()`` finishes it."""
        b, n = self.buffers, self.n_envs
        q_next, x_next, h_next = b.q[n:], b.x[n:], b.h[n:]
        if model.carry_forward:  # learn() keeps these as the carried pass: copies
            q_next, x_next, h_next = q_next.copy(), x_next.copy(), h_next.copy()
        cache = HiddenCache(x_next, None if self.net.kind == LINEAR_NET else h_next)
        obs = b.obs.copy().reshape(np.shape(model._last_obs))
        carried = self._carried_pass() if carries_pass(model, self.net) else None
        return Step(
            obs,
            b.actions.copy(),
            new_obs,
            rewards,
            dones,
            infos,
            b.td_errors.copy(),
            b.next_actions.copy(),
            q_next,
            cache,
            n_steps,
            carried,
        )

    def _keep_step_under_way(self, model: Any) -> None:
        """s and a of the step the stretch stopped in before its update (the env raised, or the TD
        error is not finite) and the pass on s where one is kept, as the Python engine leaves them."""
        b = self.buffers
        model._last_obs = b.obs.copy().reshape(np.shape(model._last_obs))
        model._last_actions = b.actions.copy()
        if self.counters[2] != 0.0:  # carry_forward or carries_pass: the pass on s of the step under way
            model._carried = self._carried_pass()

    def _carried_pass(self) -> tuple[np.ndarray, HiddenCache]:
        """The buffers' pass on the next step's s, as ``SARSA._carried`` keeps it (copies)."""
        b = self.buffers
        return b.carried_q.copy(), HiddenCache(b.carried_x.copy(), b.carried_h.copy())

    def run(self, model: Any, total_timesteps: int, max_steps: int | None, pass_episodes: int = 0) -> Step:
        """Steps until an episode ends (after going on through ``pass_episodes`` of them, each
        booked by ``SARSA._book_passed_episodes``), ``max_steps`` steps or ``total_timesteps``."""
        b = self.buffers
        self._load_state(model)
        started = time.time()
        n_steps, why, passed = run_steps(*self._call_arguments(model, total_timesteps, max_steps, pass_episodes))
        if passed:
            # Monitor's wall-clock times of the episodes the stretch went through: by their step,
            # between the stretch's start and end (its steps cost alike)
            ended = time.time()
            records = self.episode_records[:passed]
            times = started + (ended - started) * records[:, EP_STEP] / n_steps
            model._book_passed_episodes(records, times, self.env.episode_ended)
        if why == DIVERGED:
            self._keep_step_under_way(model)
        self._store_state(model, n_steps, why == DIVERGED)
        extra = {key: b.hit_wall.copy() for key in self.env.extra_info}
        new_obs, rewards, dones, infos = self.env.complete_step(
            b.new_obs.copy(), b.rewards.copy(), b.terminated.copy(), b.truncated.copy(), extra
        )
        return self._step_record(model, new_obs, rewards, dones, infos, n_steps)  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces), never dicts


#: The generic engines whose stretch is running, by ``id``: how the compiled loop of
#: :func:`run_generic_steps` reaches the VecEnv it steps (its object-mode block can only call a
#: global function with numbers and arrays).
class GenericEngine(CompiledEngine):
    """The compiled engine for any env: the env steps in Python through its VecEnv (SB3's
    ``DummyVecEnv`` or ``SubprocVecEnv``, any wrapper), the rest of each step (code, forward
    pass, kWTA, the epsilon-greedy draw, TD error, update, traces) in compiled code
    (:func:`run_generic_steps`). Like :class:`CompiledEngine` it returns to ``learn()`` once per
    episode end (or at a step a callback needs), so callbacks and logs cost nothing per step.

    :param model: a ``SARSA`` on any VecEnv
    :param net: its :class:`~sb3_kwta.q_kernels.ClosedFormNet`
    """

    name = "generic"
    #: float64 holds any VecEnv's rewards exactly (DummyVecEnv's are float32, SubprocVecEnv's
    #: float64); the TD error is formed in float64 from them, as the Python engine forms it
    reward_dtype = np.float64

    def __init__(self, model: Any, net: ClosedFormNet) -> None:
        super().__init__(model, net)
        self.last_step: tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]] | None = None

    def _call_arguments(self, model: Any, total_timesteps: int, max_steps: int | None, pass_episodes: int = 0) -> tuple:
        """:func:`run_generic_steps`'s arguments (it goes on through no episode end)."""
        limit = _UNLIMITED if max_steps is None else max_steps
        return (id(self), *self._learning_arguments(model, total_timesteps), limit)

    def prepare(self, model: Any) -> tuple[float, str]:
        """:meth:`CompiledEngine.prepare` for :func:`run_generic_steps`."""
        return _prepare_kernel(run_generic_steps, self._call_arguments(model, model._total_timesteps, None))

    def step_env(self) -> bool:
        """One ``VecEnv.step(a)`` with the buffers' actions; writes s' (the true final
        observation where an episode ended, as the Python engine takes it), r and whether each
        episode terminated (not truncated) into the buffers and keeps the VecEnv's return for
        ``learn()``. Returns whether an episode ended."""
        b, n = self.buffers, self.n_envs
        obs, rewards, dones, infos = self.env.step(b.actions.copy())
        self.last_step = (obs, rewards, dones, infos)
        next_obs, terminated = td_target_observations(obs, dones, infos)
        b.new_obs[:] = np.asarray(next_obs).reshape(n, -1)
        b.rewards[:] = rewards
        b.terminated[:] = terminated
        return bool(dones.any())

    def _store_interrupted(self, model: Any, n_steps: int) -> None:
        """The model's state after ``n_steps`` finished steps of a stretch that the env's ``step``
        (or Ctrl-C) broke off: counters, and s and a of the step under way (no episode ended in
        the stretch, so they are the buffers'), as the Python engine leaves them."""
        self._store_state(model, n_steps, False)
        if n_steps > 0:
            self._keep_step_under_way(model)

    def run(self, model: Any, total_timesteps: int, max_steps: int | None, pass_episodes: int = 0) -> Step:
        """Steps until an episode ends, ``max_steps`` steps or ``total_timesteps`` (the env
        resets in Python: no episode end is gone through, whatever ``pass_episodes``)."""
        self._load_state(model)
        start = model.num_timesteps
        RUNNING_ENGINES[id(self)] = self
        try:
            n_steps, why = run_generic_steps(*self._call_arguments(model, total_timesteps, max_steps))
        except BaseException:  # the env raised, or Ctrl-C: the model as the Python engine leaves it
            self._store_interrupted(model, (int(self.counters[0]) - start) // self.n_envs)
            raise
        finally:
            del RUNNING_ENGINES[id(self)]
        self._store_state(model, n_steps, why == DIVERGED)
        new_obs, rewards, dones, infos = self.last_step  # type: ignore[misc]  # a stretch takes at least one step
        return self._step_record(model, new_obs, rewards, dones, infos, n_steps)


class PythonEngine:
    """The reference engine: one step of Algorithm 1 for every env per :meth:`run`, in Python.

    :param net: the policy's network as closed-form kernels (:meth:`KWTAPolicy.closed_form_net`),
        or ``None`` for torch's autograd and the policy's optimizer (any policy)
    """

    name = "python"

    def __init__(self, net: ClosedFormNet | None) -> None:
        self.net = net

    def prepare(self, model: Any) -> None:
        """Nothing to make ready (the compiled engine compiles its kernel here)."""
        return None

    def run(self, model: Any, total_timesteps: int, max_steps: int | None, pass_episodes: int = 0) -> Step:
        """One step for every env: act, observe, choose a', update (``max_steps`` is always 1,
        ``pass_episodes`` is not used)."""
        net = self.net
        n_envs = model.env.num_envs
        obs, actions = model._last_obs, model._last_actions
        new_obs, rewards, dones, infos = model.env.step(actions)
        model.num_timesteps += n_envs
        model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)

        next_obs, terminated = td_target_observations(new_obs, dones, infos)

        lr = model.lr_schedule(model._current_progress_remaining)
        next_cache, carried = None, None
        if model._carried is not None:  # carry_forward (the authors' loop) or carries_pass: one pass per step
            (q_s, cache), (q_next, next_cache) = model._carried, net.q_values_with_cache(next_obs)  # type: ignore[union-attr]  # carry_forward needs the closed-form net
            q_np = q_next
        elif net is not None:
            q_np, cache = net.q_values_with_cache(np.concatenate([obs, next_obs]))
            q_s, q_next = q_np[:n_envs], q_np[n_envs:]
            next_cache = HiddenCache(*(None if a is None else a[n_envs:] for a in cache))
            cache = HiddenCache(*(None if a is None else a[:n_envs] for a in cache))
        else:
            q_both = model.policy.q_net(th.as_tensor(np.concatenate([obs, next_obs]), device=model.device))
            q_np = q_both.detach().cpu().numpy()
            q_s, q_next = q_np[:n_envs], q_np[n_envs:]

        next_actions = model._epsilon_greedy(q_next)  # a' chosen before the update
        env_index = np.arange(n_envs)
        td_errors = rewards + model.gamma * (~terminated) * q_next[env_index, next_actions] - q_s[env_index, actions]
        if not np.all(np.isfinite(td_errors)):
            model._raise_divergence(td_errors, q_np, lr)

        steps = lr * td_errors
        if model.normalize_step:  # alpha / ||grad q(s, a)||^2
            steps = steps / net.gradient_norms(cache, actions)  # type: ignore[union-attr]  # normalize_step needs the closed-form net
        if model._traces is not None:  # SARSA(lambda): e = gamma lambda e + grad q(s, a); w += alpha delta e
            net.trace_update(model._traces, cache, actions, steps, model.trace_decay, model.trace_type == "replacing")  # type: ignore[union-attr]  # traces need the closed-form net
        elif carries_pass(model, net):  # the same update; with it, the pass on s' at the new weights
            carried = net.td_update_carrying(cache, actions, steps, next_cache)  # type: ignore[union-attr,arg-type]  # carries_pass: the closed-form net, and the pass on s' keeps its net inputs
        elif net is not None:
            net.td_update(cache, actions, steps)  # w += alpha delta grad q(s, a)
        else:
            delta_t = th.as_tensor(td_errors, dtype=th.float32, device=model.device)
            actions_t = th.as_tensor(actions, device=model.device)
            update_learning_rate(model.policy.optimizer, lr)
            q_sa = q_both[:n_envs].gather(1, actions_t.long().unsqueeze(1)).squeeze(1)
            loss = -(delta_t * q_sa).sum()  # an SGD step on it is w += alpha delta grad q(s, a)
            model.policy.optimizer.zero_grad()
            loss.backward()
            model.policy.optimizer.step()
        model._n_updates += 1
        model._ep_abs_td_sum += np.abs(td_errors)
        model._ep_td_sum += td_errors
        model._ep_steps += 1
        return Step(
            obs, actions, new_obs, rewards, dones, infos, td_errors, next_actions, q_next, next_cache, 1, carried
        )


def compiled_engine_refusal(model: Any, net: ClosedFormNet | None, callback: BaseCallback) -> str | None:
    """Why the compiled engine cannot run this ``learn()``, or ``None`` when it can."""
    if net is None:
        return "the update is not the closed form (gradient='autograd', or an optimizer other than plain SGD)"
    if schedule_params(model.lr_schedule) is None:
        return f"the learning-rate schedule {model.lr_schedule!r} is neither constant nor SB3's LinearSchedule"
    if model.exploration_schedule is not None and schedule_params(model.exploration_schedule) is None:
        return f"the exploration schedule {model.exploration_schedule!r} is neither constant nor SB3's LinearSchedule"
    step_level = step_level_callback(callback)
    if step_level is not None:
        return f"callback {type(step_level).__name__} is not episode-level (it may act at any step)"
    return None


def compiled_engine(model: Any, net: ClosedFormNet) -> CompiledEngine:
    """:class:`CompiledEngine` where an array VecEnv steps the env (the paper's three tasks,
    Gymnasium's CartPole-v1, MountainCar-v0 and Acrobot-v1), else :class:`GenericEngine`."""
    whole_step = type(model.env) in VEC_ENVS.values()
    return CompiledEngine(model, net) if whole_step else GenericEngine(model, net)


def choose_engine(
    model: Any, net: ClosedFormNet | None, callback: BaseCallback, ready: CompiledEngine | None = None
) -> PythonEngine | CompiledEngine:
    """The engine of this ``learn()``, from ``model.engine``: the one place it is chosen.

    ``"auto"`` takes the compiled engine when it can run (:func:`compiled_engine_refusal`),
    ``"compiled"`` raises :class:`~sb3_kwta.errors.ConfigError` saying why it cannot,
    ``"python"`` always takes the Python engine. ``ready``: a compiled engine made earlier in
    this ``learn()`` (its kernel prepared before the callbacks started), used if it can run.
    """
    if model.engine == "python":
        return PythonEngine(net)
    reason = compiled_engine_refusal(model, net, callback)
    if reason is None:
        return ready if ready is not None else compiled_engine(model, net)  # type: ignore[arg-type]  # no refusal: net is the closed-form net
    if model.engine == "compiled":
        raise ConfigError(f"engine='compiled' cannot run here: {reason} (use engine='auto' or 'python')")
    return PythonEngine(net)
