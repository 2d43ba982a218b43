"""On-policy one-step SARSA with a neural Q function (paper, Algorithm 1)."""

from __future__ import annotations

import io
import os
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import LinearSchedule, safe_mean
from stable_baselines3.common.vec_env import VecEnv

from sb3_kwta.encoding import RANGE_WARMUP_STEPS, measured_code_range, normalized_code_range, uses_one_hot
from sb3_kwta.engine import CompiledEngine, Step, carries_pass, choose_engine, compiled_engine, compiled_engine_refusal
from sb3_kwta.engine_callbacks import acts_on_episode_ends, calls_until_needed, skip_calls
from sb3_kwta.engine_loops import (
    EP_ABS_TD,
    EP_ENV,
    EP_LENGTH,
    EP_RETURN,
    EP_STEP,
    EP_TD_STEPS,
    EP_TERMINATED,
    EP_TIMESTEPS,
)
from sb3_kwta.envs.vec_env import ArrayVecEnv, as_array_vec_env
from sb3_kwta.errors import ConfigError, DivergenceError
from sb3_kwta.model_file import check_model_file
from sb3_kwta.policies import KWTAPolicy, check_policy_kwargs
from sb3_kwta.q_kernels import ClosedFormNet, HiddenCache
from sb3_kwta.sarsa_checks import (
    DEFAULT_LEARNING_RATES,
    check_action_space,
    check_args,
    check_update_settings,
)

SelfSARSA = TypeVar("SelfSARSA", bound="SARSA")


class SARSA(BaseAlgorithm):
    """SARSA: on-policy TD control (Rafati & Noelle, Algorithm 1).

    At every step, for every environment of the VecEnv: take ``a``, observe ``r, s'``,
    choose ``a'`` at ``s'`` epsilon-greedily (an independent draw per env) *before*
    the update, then

        delta = r + gamma q(s', a') - q(s, a)        (delta = r - q(s, a) at a terminal s')
        w    += alpha * delta * grad_w q(s, a)        (only the taken action's output)

    and carry ``a'`` forward. On truncation (the step limit ``T``) the target
    bootstraps from the true final observation with an action drawn there. With
    ``n_envs > 1`` the errors of all envs of one step form one update (their sum).
    Both Q values of a step come from one forward pass at the current weights.

    Epsilon: callbacks run after each step's update (SB3's order), so an epsilon a callback
    changes at an episode's end applies from the second action of the next episode on (the
    first one is drawn at the reset state within the step, before the callback runs).

    :param policy: ``"KWTAPolicy"`` (alias ``"MlpPolicy"``) or a policy class
    :param env: the environment (a Gymnasium env, its registered id, or a VecEnv)
    :param learning_rate: alpha, a float or a schedule of the remaining progress
        (paper: 0.005 puddle world, 0.001 mountain car, 0.0001 acrobot); ``None`` (default):
        :data:`DEFAULT_LEARNING_RATES` by the input code and network, 0.005 (the paper's puddle
        world) and 0.3 for the Linear network on a one-hot code (tabular SARSA's; measured in
        ``benchmarks/defaults.py``)
    :param gamma: discount factor (paper: 0.99)
    :param exploration_initial_eps: epsilon at the start of the linear schedule
    :param exploration_final_eps: epsilon at the end of the linear schedule
    :param exploration_fraction: fraction of ``total_timesteps`` over which epsilon
        goes linearly from initial to final. The paper's own schedules are callbacks
        (:mod:`sb3_kwta.callbacks`) which replace this schedule when they run.
    :param gradient: ``"closed_form"`` (the network's gradient written out, fast),
        ``"autograd"`` (loss ``-delta q(s, a)`` through the policy's optimizer) or
        ``"auto"``: closed form whenever the optimizer is plain SGD
    :param carry_forward: ``False`` (default): ``q(s, a)`` and ``grad q(s, a)`` come from a pass
        at the current weights. ``True``: the authors' Matlab loop, which carries ``q(s', .)``
        and the hidden activity of ``s'`` from the pass before an update into the next step's
        TD error and gradient (one pass per step, one update old). Needs the closed form.
    :param trace_lambda: lambda of SARSA(lambda)'s eligibility traces (beyond the paper; Sutton &
        Barto, 2nd ed., ch. 12): ``e <- gamma * lambda * e + grad q(s, a)``, then
        ``w += alpha * delta * e``, over every weight; one set of traces per env, zeroed when its
        episode ends (terminated or truncated; a truncated step still bootstraps). ``0`` (default)
        is Algorithm 1, bit for bit. Needs the closed-form update (plain SGD)
    :param trace_type: ``"accumulating"`` (default) or ``"replacing"`` (``e = 1`` for the active
        features, the textbook's variant for binary features: only for the Linear network on a
        one-hot or tile code; a hidden layer's gradient is real-valued and signed, so "replacing" has no
        meaning there)
    :param normalize_step: divide each update's ``alpha * delta`` by ``||grad_w q(s, a)||^2`` (beyond the
        paper; normalised LMS), so that ``learning_rate`` is the fraction of the TD error one update
        removes at ``(s, a)`` (exactly so for the Linear network without traces; to first order with a
        hidden layer) and one value works across codes and network sizes: with ``n`` tilings and a
        bias it is ``alpha / (n + 1)``. Needs the closed-form update
    :param engine: ``"python"``: every step in Python (:class:`sb3_kwta.engine.PythonEngine`, whose
        arithmetic calls the same compiled kernels on the closed-form path); ``"compiled"``: whole
        stretches of steps in compiled code (:mod:`sb3_kwta.engine`, the same arithmetic and
        random draws). Where an array VecEnv steps the env (the paper's three tasks; Gymnasium's
        CartPole-v1, MountainCar-v0 and Acrobot-v1 from their id or ``gym.make``, bare or in SB3's
        ``Monitor``) the whole step is compiled (:class:`~sb3_kwta.engine.CompiledEngine`); on any
        other env the env steps in Python through its VecEnv and the rest of each step is compiled
        (:class:`~sb3_kwta.engine.GenericEngine`, ``engine_used == "generic"``). It needs the
        closed-form update (plain SGD), constant or linear schedules, and callbacks that are
        episode-level or on a schedule it foresees (a class that sets ``episode_level = True``:
        the paper's epsilon, stopping, frozen-test and checkpoint callbacks; SB3's
        ``CallbackList``, ``ProgressBarCallback``, ``StopTrainingOnMaxEpisodes``, and
        ``EvalCallback``, ``CheckpointCallback`` and ``EveryNTimesteps``, at whose steps a stretch
        stops). ``"auto"`` (default): compiled whenever it can run, else Python (with
        ``verbose=1`` the log line says why).
        :attr:`engine_used` tells which ran.
    :param stats_window_size: episodes averaged for the rollout logs
    :param policy_kwargs: arguments of the policy (``net``, ``n_hidden``, ``k``, ...)
    :param tensorboard_log: folder for TensorBoard logs (None: none)
    :param verbose: 0 silent, 1 training logs, 2 debug
    :param seed: seed of the algorithm's random generator, torch and the env
    :param device: torch device; the networks are small, so "cpu" is the default
    :param _init_setup_model: build the network at construction (False for ``load``)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"KWTAPolicy": KWTAPolicy, "MlpPolicy": KWTAPolicy}
    policy: KWTAPolicy
    exploration_schedule: Schedule | None

    def __init__(
        self,
        policy: str | type[KWTAPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule | None = None,
        gamma: float = 0.99,
        exploration_initial_eps: float = 0.1,
        exploration_final_eps: float = 0.0001,
        exploration_fraction: float = 0.5,
        gradient: str = "auto",
        carry_forward: bool = False,
        trace_lambda: float = 0.0,
        trace_type: str = "accumulating",
        normalize_step: bool = False,
        engine: str = "auto",
        stats_window_size: int = 100,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        check_args(
            learning_rate,
            gamma,
            exploration_initial_eps,
            exploration_final_eps,
            exploration_fraction,
            gradient,
            engine,
            trace_lambda,
            trace_type,
        )
        super().__init__(
            policy,
            env,
            learning_rate,  # type: ignore[arg-type]  # None is replaced by the default just after
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
        )
        if self.learning_rate is None:
            one_hot = getattr(self, "observation_space", None) is not None and uses_one_hot(
                self.observation_space, self.policy_kwargs.get("code", "auto")
            )
            net = self.policy_kwargs.get("net") or ("linear" if one_hot else "kwta")  # KWTAPolicy's default net
            code = "gaussian" if not one_hot else ("one_hot" if net == "linear" else "one_hot_hidden_layer")
            self.learning_rate = DEFAULT_LEARNING_RATES[code]
        if getattr(self, "action_space", None) is not None:
            check_action_space(self.action_space)
        self.gamma = gamma
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_fraction = exploration_fraction
        self.exploration_rate = exploration_initial_eps
        self.gradient = gradient
        self.carry_forward = bool(carry_forward)
        self.trace_lambda, self.trace_type = float(trace_lambda), trace_type
        self.normalize_step = bool(normalize_step)
        #: SARSA(lambda)'s eligibility traces, one set per env (``None`` until learn() needs them)
        self._traces: tuple[np.ndarray, ...] | None = None
        self.engine = engine
        self.engine_used: str | None = None  # which engine the last learn() ran
        #: how the last learn() made the compiled engine's kernel ready: (seconds, "compiled" |
        #: "cache" | "memory"), ``None`` when the Python engine ran
        self.kernel_preparation: tuple[float, str] | None = None
        #: q(s, .) and the activity of s kept from the last update (carry_forward: at the old weights;
        #: engine.carries_pass: at the new ones), else None
        self._carried: tuple[np.ndarray, HiddenCache] | None = None
        self._n_updates = 0
        self._last_actions: np.ndarray | None = None
        if _init_setup_model:
            self._setup_model()

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        """SB3's alias lookup, with an error that says why SB3's other policy names do not exist here."""
        if policy_name in self.policy_aliases:
            return self.policy_aliases[policy_name]
        raise ConfigError(
            f"SARSA has no policy {policy_name!r}; use one of {sorted(self.policy_aliases)} or a KWTAPolicy "
            "subclass. Its networks start with the Gaussian population code of section 3.3 (a 1-D Box "
            "observation space) or a one-hot code (Discrete, MultiDiscrete, MultiBinary): no images as for "
            "CnnPolicy, no Dict as for MultiInputPolicy; and a Discrete action space"
        )

    def _setup_model(self) -> None:
        # a misspelt key (dict(n_hiden=100)) in one line with the allowed ones, not the policy's TypeError
        check_policy_kwargs(type(self), self.policy_class, self.policy_kwargs, "policy_kwargs")
        if "_rng" not in self.__dict__:  # constructing; a loaded model (load sets _rng first) keeps its code
            self._measure_code_range()
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        # The algorithm's own generator drives every epsilon-greedy draw; it is saved with
        # the model, so a resumed run draws what an uninterrupted one would have. (``load``
        # restores the saved attributes before calling _setup_model: keep them.)
        if "_rng" not in self.__dict__:
            self._rng = np.random.default_rng(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]  # policy_aliases hold KWTAPolicy only
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        ).to(self.device)
        self.policy.share_target_network()  # no target network in SARSA: store the weights once
        if "exploration_schedule" not in self.__dict__:  # a loaded model keeps its (callback's) schedule
            self.exploration_schedule = LinearSchedule(
                self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
            )
        check_update_settings(self)

    def _ready_traces(self, net: ClosedFormNet | None, keep: bool) -> None:
        """Zero traces for this learn(), unless ``keep`` (its episodes go on from the last learn() or a
        checkpoint) and the ones held fit the network and the VecEnv."""
        if self.trace_lambda == 0.0 or net is None:
            self._traces = None
            return
        fresh = net.new_traces(self.env.num_envs)  # type: ignore[union-attr]  # the env is set before learn() steps
        if not keep or self._traces is None or [t.shape for t in self._traces] != [t.shape for t in fresh]:
            self._traces = fresh

    def _measure_code_range(self) -> None:
        """A ``Box`` with an infinite bound and no ``low``/``high`` in ``policy_kwargs``: the Gaussian
        code's range measured on a copy of the env (:func:`~sb3_kwta.encoding.measured_code_range`;
        under ``VecNormalize``, its ``clip_obs``), kept in ``policy_kwargs`` (so the saved model has
        it). The training env is not touched."""
        if self.env is None:
            return
        measured = measured_code_range(self.env, self.observation_space, self.policy_kwargs, self.seed)
        if measured is not None:
            self.policy_kwargs = measured
            if self.verbose >= 1:
                low, high = measured["low"], measured["high"]
                normalized = normalized_code_range(self.env, self.observation_space) is not None
                source = "VecNormalize's clip_obs" if normalized else f"{RANGE_WARMUP_STEPS} random steps"
                print(f"SARSA: the code's range from {source}: low={low}, high={high}")

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        """SB3's wrapping, except that a single env of the three tasks (bare or straight from
        ``gymnasium.make``) is stepped by its array VecEnv, which gives the same transitions and
        Monitor's episode info at a fraction of the per-step cost (:mod:`sb3_kwta.envs.vec_env`)."""
        fast = as_array_vec_env(env) if isinstance(env, gym.Env) and monitor_wrapper else None
        return fast if fast is not None else BaseAlgorithm._wrap_env(env, verbose, monitor_wrapper)

    @property
    def trace_decay(self) -> float:
        """``gamma * lambda``, the traces' decay per step."""
        return self.gamma * self.trace_lambda

    def closed_form_available(self) -> bool:
        return (
            isinstance(self.policy, KWTAPolicy)
            and self.policy.has_closed_form_update()
            and self.policy.head.weight.device.type == "cpu"
        )

    # --- Algorithm 1 --------------------------------------------------------------------

    def _epsilon_greedy(self, q_values: np.ndarray) -> np.ndarray:
        """One independent epsilon-greedy draw per row (paper, eq. eps-greedy)."""
        n, n_actions = q_values.shape
        actions = q_values.argmax(axis=1)
        explore = self._rng.random(n) < self.exploration_rate
        if explore.any():  # type: ignore[attr-defined]  # a numpy bool array -- random actions are drawn only for the envs that explore
            actions[explore] = self._rng.integers(n_actions, size=int(explore.sum()))  # type: ignore[attr-defined]  # a numpy bool array
        return actions

    def _q_values(self, obs: np.ndarray, net: ClosedFormNet | None = None) -> np.ndarray:
        if net is not None:
            return net.q_values_with_cache(obs)[0]
        with th.no_grad():
            return self.policy.q_net(th.as_tensor(obs, device=self.device)).cpu().numpy()

    def learn(
        self: SelfSARSA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = 10,
        tb_log_name: str = "SARSA",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSARSA:
        """Train for ``total_timesteps`` environment steps (summed over envs).

        Set up, then loop: the engine chosen once (:func:`sb3_kwta.engine.choose_engine`) takes
        one step of Algorithm 1 (:class:`~sb3_kwta.engine.PythonEngine`) or a compiled stretch of
        the same steps (:class:`~sb3_kwta.engine.CompiledEngine`); :meth:`_finish_step` then handles
        episode ends, the epsilon schedule, the callbacks and the logs for both.

        :param total_timesteps: environment steps to take
        :param callback: SB3 callback(s). ``on_step`` is called after every vectorised step, after
            its update (with the compiled engine: at the steps they ask for and, when one of them
            acts on episode ends, at every step on which an episode ends, with ``n_calls`` and
            ``num_timesteps`` as if called at every step; the callbacks that act at neither
            miss nothing: :func:`~sb3_kwta.engine_callbacks.acts_on_episode_ends`).
            SARSA updates online, so SB3's rollout (collect, then train) is read as the stretch of
            steps up to an episode end: ``on_rollout_start`` before the first step and after each
            episode end, ``on_rollout_end`` after the ``on_step`` of a step in which an episode of
            any env ended, and after the last step (unless a callback stopped training: SB3 does
            not call it then either). Both engines call them at the same steps.
        :param log_interval: write the logs every this many episodes (None: never)
        :param tb_log_name: name of the TensorBoard run
        :param reset_num_timesteps: start the step counter (and the episodes) anew
        :param progress_bar: show a tqdm/rich progress bar
        """
        if log_interval is not None and (
            isinstance(log_interval, bool) or not isinstance(log_interval, (int, np.integer)) or log_interval < 1
        ):
            raise ConfigError(f"log_interval must be an integer >= 1 (episodes) or None (never), got {log_interval!r}")
        need_first_actions = reset_num_timesteps or self._last_obs is None or self._last_actions is None
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if reset_num_timesteps or not hasattr(self, "_ep_abs_td_sum"):
            self._reset_episode_stats(keep_td_window=not reset_num_timesteps)
        assert self.env is not None
        use_closed_form = self.gradient == "closed_form" or (self.gradient == "auto" and self.closed_form_available())
        # the network as compiled-kernel views of the parameters: the closed-form step without torch
        net = self.policy.closed_form_net() if use_closed_form else None
        self._ready_traces(net, keep=not need_first_actions)
        self._drop_stale_carried_pass(net)
        # SB3's convention (DQN's train()): training mode while learning, whatever predict() left
        # (it matters for dropout or batch norm on the autograd path)
        self.policy.set_training_mode(True)
        # numba's compile (or cache load) of the kernel comes before the callbacks start, so that
        # no callback's clock (the frozen tests' training CPU seconds) counts it
        steps_left = self.num_timesteps < total_timesteps  # learn(0) compiles nothing
        ready = self._compiled_engine_if_possible(net, callback) if steps_left else None
        self.kernel_preparation = ready.prepare(self) if ready is not None else None
        callback.on_training_start(locals(), globals())  # the paper's epsilon callbacks set epsilon here
        if need_first_actions:
            self._last_actions = self._epsilon_greedy(self._q_values(self._last_obs, net))  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces), never dicts
            self._carried = None
        # the choice itself comes after on_training_start: the callbacks may have set the schedules
        engine = choose_engine(self, net, callback, ready)
        if engine.name == "python":
            self.kernel_preparation = None
        elif self.kernel_preparation is None and steps_left:
            self.kernel_preparation = engine.prepare(self)
        self.engine_used = engine.name
        if self.verbose >= 1:
            print(self._engine_log_line(engine.name, net, callback))
        in_rollout, stopped = False, False
        # a compiled stretch may go on through episode ends that no callback acts on
        episode_callbacks = acts_on_episode_ends(callback)
        while self.num_timesteps < total_timesteps:
            if not in_rollout:
                callback.on_rollout_start()
                in_rollout = True
            pass_episodes = 0 if episode_callbacks else self._episodes_before_log(log_interval)
            step = engine.run(self, total_timesteps, calls_until_needed(callback), pass_episodes)
            if not self._finish_step(step, net, callback, log_interval):
                stopped = True  # as in SB3, a callback's stop ends the rollout without on_rollout_end
                break
            if step.dones.any():
                callback.on_rollout_end()
                in_rollout = False

        if in_rollout and not stopped:
            callback.on_rollout_end()
        # the train/* values of the last update stay readable in logger.name_to_value, as after
        # SB3's train() (dump_logs clears them)
        self._record_train_logs()
        self._carried_weights = self._weights_token()
        callback.on_training_end()
        return self

    def _weights_token(self) -> tuple[Any, ...]:
        """Which weights the kept pass was made with: the parameters' storage and torch's version
        counters, which every torch write to them (``set_parameters``, ``load_state_dict``, an
        in-place op) advances; the closed-form update writes through numpy views and does not."""
        return tuple((p.data_ptr(), p._version) for p in self.policy.parameters())

    def _drop_stale_carried_pass(self, net: ClosedFormNet | None) -> None:
        """Forget the kept pass on s (``_carried``) unless this ``learn()`` uses one (``carry_forward``
        or :func:`~sb3_kwta.engine.carries_pass`: traces, the gradient or the device may have changed
        since it was made) and the weights are still those it was made with (a ``set_parameters``
        or ``load_state_dict`` between two calls of ``learn()``; a ``copy.deepcopy`` too, whose
        tensors are new). Then q(s, .) comes from a pass at the current weights, as at an
        episode's start. Weights changed through numpy views, or by a callback during ``learn()``,
        are not seen."""
        uses_it = self.carry_forward or carries_pass(self, net)
        if not uses_it or getattr(self, "_carried_weights", None) != self._weights_token():
            self._carried = None

    def _engine_log_line(self, engine: str, net: ClosedFormNet | None, callback: BaseCallback) -> str:
        """``verbose=1``'s first line: the engine, how its kernel was made ready, and why not compiled."""
        notes = [_kernel_note(self.kernel_preparation)]
        if engine == "python" and self.engine == "auto":
            notes.append(str(compiled_engine_refusal(self, net, callback)))
        if engine == "generic":
            notes.append(
                f"the env steps in Python through its {type(self.env).__name__}, the rest of each step compiled"
            )
        note = "; ".join(n for n in notes if n)
        return f"SARSA: {engine} engine" + (f" ({note})" if note else "")

    def _record_train_logs(self) -> None:
        """Record SB3's ``train/*`` keys (and ``train/td_error``): at each episode end, where the
        episode's TD error is produced, and at the end of ``learn()``."""
        window = self.ep_td_error_buffer
        if len(window) > 0:  # the mean of the last episodes' mean |delta| (plain sum: called per episode)
            self.logger.record("train/td_error", sum(window) / len(window))
        self.logger.record("train/learning_rate", self.lr_schedule(self._current_progress_remaining))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _finish_step(
        self, step: Step, net: ClosedFormNet | None, callback: BaseCallback, log_interval: int | None
    ) -> bool:
        """The rest of a step, after its update: episode ends, epsilon schedule, callbacks, logs.

        :return: whether training goes on
        """
        obs, actions, new_obs, rewards, dones, infos, td_errors, next_actions, q_next, next_cache, n_steps, carried = (
            step
        )
        # the pass on the next step's s that the engines keep: carry_forward's at the old weights,
        # or the update's at the new ones (engine.carries_pass), else none
        carried = (q_next, next_cache) if self.carry_forward else carried  # type: ignore[assignment]  # the cache exists when carry_forward is on
        any_done = bool(dones.any())
        if any_done:
            # Algorithm 1, "initialize s; choose a": the first action of a new episode is
            # drawn at the reset observation with the weights as they are now.
            done_idx = np.flatnonzero(dones)
            if carried is not None:  # the new episode's s: its pass at the updated weights is carried
                q_reset, reset_cache = net.q_values_with_cache(new_obs[done_idx])  # type: ignore[union-attr]  # the closed-form path: net is built
                carried[0][done_idx] = q_reset
                for kept, fresh in zip(carried[1], reset_cache):
                    if kept is not None:
                        kept[done_idx] = fresh
            else:
                q_reset = self._q_values(new_obs[done_idx], net)
            next_actions[done_idx] = self._epsilon_greedy(q_reset)
            if self._traces is not None:  # an episode's traces end with it
                for trace in self._traces:
                    trace[done_idx] = 0.0
            for i in done_idx:
                n_td = self._ep_steps[i]
                mean_abs_td = float(self._ep_abs_td_sum[i] / n_td)
                infos[i].update(
                    td_error=mean_abs_td, td_error_signed=float(self._ep_td_sum[i] / n_td), td_error_steps=int(n_td)
                )
                self.ep_td_error_buffer.append(mean_abs_td)
                self._ep_abs_td_sum[i] = self._ep_td_sum[i] = 0.0
                self._ep_steps[i] = 0
            self._update_info_buffer(infos, dones)
            self._record_train_logs()
        self._last_obs, self._last_actions = new_obs, next_actions
        self._carried = carried

        if self.exploration_schedule is not None:
            self.exploration_rate = float(self.exploration_schedule(self._current_progress_remaining))
        if n_steps > 1:  # a compiled stretch: the callbacks were not needed at its earlier steps
            skip_calls(callback, n_steps - 1, self.env.num_envs)  # type: ignore[union-attr]  # the env is set before learn() steps
        callback.update_locals(locals())
        if not callback.on_step():
            return False

        if any_done:
            for _ in range(int(dones.sum())):
                self._episode_num += 1
                if log_interval is not None and self._episode_num % log_interval == 0:
                    self.dump_logs()
        return True

    def _episodes_before_log(self, log_interval: int | None) -> int:
        """Episode ends before the one at which the logs are written (all, with no logs)."""
        if log_interval is None:
            return 2**62
        return log_interval - 1 - self._episode_num % log_interval

    def _book_passed_episodes(
        self, records: np.ndarray, times: np.ndarray, episode_ended: Callable[..., tuple[dict[str, Any], bool | None]]
    ) -> None:
        """What :meth:`_finish_step` does at an episode's end, for the episodes that a compiled
        stretch went on through (it reset their envs and drew their first actions), in order:
        Monitor's record of the episode and its success (``episode_ended``, the VecEnv's; ``times``
        the episodes' wall-clock ends) into SB3's info buffers (as ``_update_info_buffer`` puts a
        step's infos), its TD error into the ``train/td_error`` window, and the episode count (no
        logs are written at these episodes: :meth:`_episodes_before_log`). The ``train/*`` values
        are recorded as at the last of them. No callback is called: none in the tree acts on
        episode ends."""
        columns = [EP_ENV, EP_RETURN, EP_LENGTH, EP_TERMINATED, EP_ABS_TD, EP_TD_STEPS]
        for (i, episode_return, length, terminated, abs_td, n_td), at in zip(
            records[:, columns].tolist(), times.tolist()
        ):
            episode, success = episode_ended(int(i), episode_return, int(length), bool(terminated), at)
            self.ep_info_buffer.append(episode)  # type: ignore[union-attr]  # SB3 sets the buffers in _setup_learn
            if success is not None:
                self.ep_success_buffer.append(success)  # type: ignore[union-attr]  # SB3 sets the buffers in _setup_learn
            self.ep_td_error_buffer.append(abs_td / n_td)
        self._episode_num += len(records)
        # the stretch's counters are those of its start until the engine stores them
        timesteps, n_updates = self.num_timesteps, self._n_updates
        self._update_current_progress_remaining(int(records[-1, EP_TIMESTEPS]), self._total_timesteps)
        self._n_updates += int(records[-1, EP_STEP])
        self._record_train_logs()
        self._n_updates = n_updates
        self._update_current_progress_remaining(timesteps, self._total_timesteps)

    def _compiled_engine_if_possible(self, net: ClosedFormNet | None, callback: BaseCallback) -> CompiledEngine | None:
        """The compiled engine if it can run this ``learn()`` as the callbacks stand before
        ``on_training_start`` (its kernel is then prepared before their clocks start), else ``None``."""
        if self.engine == "python" or compiled_engine_refusal(self, net, callback) is not None:
            return None
        return compiled_engine(self, net)  # type: ignore[arg-type]  # no refusal: net is the closed-form net

    def _reset_episode_stats(self, keep_td_window: bool = False) -> None:
        """Zero the per-env episode sums; start a new ``train/td_error`` window unless kept
        (a loaded model continuing with ``reset_num_timesteps=False`` keeps it, as SB3 keeps
        ``ep_info_buffer``)."""
        n_envs = self.env.num_envs if self.env is not None else 1
        self._ep_abs_td_sum = np.zeros(n_envs)
        self._ep_td_sum = np.zeros(n_envs)
        self._ep_steps = np.zeros(n_envs, dtype=np.int64)
        if not (keep_td_window and hasattr(self, "ep_td_error_buffer")):
            self.ep_td_error_buffer: deque[float] = deque(maxlen=self._stats_window_size)

    def _raise_divergence(self, td_errors: np.ndarray, q_values: np.ndarray, lr: float) -> None:
        bad = td_errors[~np.isfinite(td_errors)][0]
        finite = np.abs(q_values[np.isfinite(q_values)])
        largest = f"largest finite |Q| {finite.max():.3g}" if finite.size else "no finite Q value left"
        raise DivergenceError(
            f"SARSA diverged at timestep {self.num_timesteps}: TD error {bad} ({largest}). "
            f"The learning rate {lr:g} is probably too large for this network; lower `learning_rate`."
        )

    def dump_logs(self) -> None:
        """Write the rollout, train and time logs (SB3's keys plus ``train/td_error``)."""
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(self.ep_info_buffer) > 0:  # type: ignore[arg-type]  # SB3 sets the buffers in _setup_learn
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))  # type: ignore[union-attr]  # SB3 sets the buffers in _setup_learn
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))  # type: ignore[union-attr]  # SB3 sets the buffers in _setup_learn
        if len(self.ep_success_buffer) > 0:  # type: ignore[arg-type]  # SB3 sets the buffers in _setup_learn
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))  # type: ignore[arg-type]  # SB3 sets the buffers in _setup_learn
        self.logger.record("rollout/exploration_rate", self.exploration_rate)
        self._record_train_logs()
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy action (``deterministic=True``) or epsilon-greedy with ``exploration_rate``.

        The greedy action of a :class:`~sb3_kwta.policies.KWTAPolicy` comes from the compiled
        forward pass that training uses (the same arg max as the torch module, lowest index on
        ties), at a fraction of the torch module's cost per call.

        Exploration here uses numpy's global generator, as SB3's DQN does, so that
        calling ``predict`` never shifts the training draws.
        """
        if not deterministic and np.random.rand() < self.exploration_rate:
            if self.policy.is_vectorized_observation(observation):
                return np.array([self.action_space.sample() for _ in range(np.shape(observation)[0])]), state  # type: ignore[arg-type]  # observations are arrays (Box or discrete spaces), never dicts
            return np.array(self.action_space.sample()), state
        net = self._forward_net()
        if net is None or isinstance(observation, dict):
            return self.policy.predict(observation, state, episode_start, deterministic)
        # the greedy action from the compiled forward pass that training uses (about 20x faster
        # than the torch module's; its Q values agree with torch's to float32 rounding)
        self.policy.set_training_mode(False)  # as SB3's predict leaves it
        vectorized = self.policy.is_vectorized_observation(observation)
        obs = np.asarray(observation)
        q, _ = net.q_values_with_cache(obs if vectorized else obs[None])
        actions = q.argmax(axis=1)
        return (actions if vectorized else actions.squeeze(axis=0)), state

    def _forward_net(self) -> ClosedFormNet | None:
        """The policy's network as compiled-kernel views of its parameters (kept while they
        are the same tensors), or ``None`` unless the policy is a :class:`KWTAPolicy` itself
        (not a subclass) on the CPU."""
        if type(self.policy) is not KWTAPolicy or self.device.type != "cpu":
            return None  # a subclass may have changed the network: its torch module decides
        key = (id(self.policy), tuple(p.data_ptr() for p in self.policy.parameters()))
        cached = getattr(self, "_forward_net_cache", None)
        if cached is None or cached[0] != key:
            cached = (key, self.policy.closed_form_net())
            self._forward_net_cache = cached
        return cached[1]

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfSARSA],
        path: str | os.PathLike | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfSARSA:
        """SB3's ``load``, after checking that ``path`` is a model file.

        A missing, truncated or foreign file raises ``FileNotFoundError``/``ValueError``
        naming the path, rather than a zipfile or assertion error from inside SB3.
        This unpickles the file (cloudpickle): only for trusted files; for others use
        :func:`sb3_kwta.checkpoint.load_weights`.
        """
        if isinstance(path, (str, os.PathLike)):
            path = check_model_file(path)
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        model._carried_weights = model._weights_token()  # the saved pass goes with the saved weights
        if env is not None:
            model._warn_if_normalized_beyond_the_code()
        if env is not None and not force_reset:
            model._continue_from_env_state()
        return model

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env``; with ``force_reset=False`` learning goes on from the env's state (see
        :meth:`_continue_from_env_state`). Setting the model's own env again changes nothing. The
        input code keeps the range chosen at construction: a ``VecNormalize`` set now, whose
        observations the code's range was not made for, is warned about."""
        same_env = env is self.env
        super().set_env(env, force_reset)
        self._warn_if_normalized_beyond_the_code()
        if not force_reset and not same_env:
            self._continue_from_env_state()

    def _warn_if_normalized_beyond_the_code(self) -> None:
        """Warn when the env now normalizes observations (``VecNormalize``) to a range the Gaussian
        code was not built on (a model made or trained on the raw env)."""
        normalized = normalized_code_range(self.env, self.observation_space)
        encoder: Any = getattr(getattr(self.policy, "extractor", None), "encoder", None)
        if normalized is None or encoder is None or getattr(encoder, "code", None) != "gaussian":
            return
        if not (np.allclose(encoder.low, normalized[0]) and np.allclose(encoder.high, normalized[1])):
            warnings.warn(
                f"the env normalizes observations (VecNormalize, clip_obs={normalized[1][0]:g}), but the model's "
                f"input code spans low={np.round(encoder.low, 4).tolist()}, high={np.round(encoder.high, 4).tolist()}, "
                "chosen when it was made: values beyond it are coded as its nearest end. Make the model "
                "on the VecNormalize env (or give policy_kwargs low/high) for a code of what the policy sees",
                stacklevel=3,
            )

    def _continue_from_env_state(self) -> None:
        """After ``load``/``set_env`` with ``force_reset=False``: the next ``learn()`` goes on from
        the state the given env is in, not from the observation saved with the model.

        The array VecEnv of one of the paper's tasks takes over a used env's state, so ``s`` of the
        first update is that env's current observation and the first action is drawn there
        (the new VecEnv counts the episode's return from this point on). An env that was never
        reset has no state to go on from: then all envs are reset first, as with
        ``force_reset=True`` (with several envs, also those that had a state). Any other VecEnv,
        including a wrapper (VecNormalize) around an array VecEnv, keeps the saved observation, as
        SB3 keeps it.
        """
        if not isinstance(self.env, ArrayVecEnv):
            return
        self._last_obs = self.env.current_observations()
        self._last_actions, self._carried = None, None

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_ep_abs_td_sum",
            "_ep_td_sum",
            "_ep_steps",
            "kernel_preparation",
            "_traces",
            "_forward_net_cache",
            "_carried_weights",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []


def _kernel_note(kernel: tuple[float, str] | None) -> str:
    """The log line's account of how the compiled kernel was made ready ("" when there is none to give)."""
    if kernel is None or kernel[1] == "memory":
        return ""
    seconds, source = kernel
    if source == "compiled":
        return f"kernel compiled in {seconds:.1f} s, cached for later runs"
    return f"kernel loaded from numba's cache in {seconds:.2f} s"
