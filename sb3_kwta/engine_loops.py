"""SARSA's compiled loops: Algorithm 1's update (:func:`sarsa_update`) and the stretches of steps
around it, on an array VecEnv (:func:`run_steps`, the env stepped in compiled code too) or on any
VecEnv (:func:`run_generic_steps`, the env stepped in Python through numba's object mode).

The engines of :mod:`sb3_kwta.engine` call these; :class:`Buffers` are the arrays they share.
A stretch stops after the update of a step on which an episode ended (:func:`run_steps` may go on
through a number of them, :func:`_start_episodes`), after ``max_steps`` steps, at
``total_timesteps``, or before the update of a step whose TD error is not finite.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np
from numba import njit
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from sb3_kwta.encoding import encode_into
from sb3_kwta.envs.array_vec_env import reset_env, step_env
from sb3_kwta.q_kernels import (
    forward_into,
    gradient_norms_into,
    heads_into,
    q_values_into,
    td_update_carrying,
    td_update_into,
    td_update_then_forward,
    trace_update_into,
)

#: Why a stretch stopped (GO_ON: it has not).
STEP_LIMIT, EPISODE_END, TOTAL_REACHED, DIVERGED, GO_ON = 0, 1, 2, 3, -1
#: Schedule kinds of :func:`schedule_params`.
CONSTANT, LINEAR = 0, 1


def schedule_params(schedule: Any) -> tuple[int, float, float, float] | None:
    """A schedule as ``(kind, start, end, end_fraction)`` for the compiled loop.

    Handles SB3's ``ConstantSchedule`` and ``LinearSchedule`` (also inside ``FloatSchedule``);
    ``None`` for any other callable, which the compiled loop cannot evaluate.
    """
    while isinstance(schedule, FloatSchedule):
        schedule = schedule.value_schedule
    if isinstance(schedule, ConstantSchedule):
        return CONSTANT, float(schedule.val), float(schedule.val), 1.0
    if isinstance(schedule, LinearSchedule):
        return LINEAR, float(schedule.start), float(schedule.end), float(schedule.end_fraction)
    return None


@njit(cache=True)
def _schedule_value(params, progress_remaining):
    """SB3's ``ConstantSchedule``/``LinearSchedule`` at ``progress_remaining``, the same float ops."""
    kind, start, end, end_fraction = params
    if kind == CONSTANT:
        return start
    if (1 - progress_remaining) > end_fraction:
        return end
    return start + (1 - progress_remaining) * (end - start) / end_fraction


@njit(cache=True)
def _epsilon_greedy_into(q, epsilon, rng, rows, actions, draws):
    """:meth:`SARSA._epsilon_greedy` of ``q[rows]`` into ``actions[rows]``: all uniform draws
    first, then one random action for each row that explores (numpy's draw order)."""
    n_actions = q.shape[1]
    for r in rows:
        best = 0
        for a in range(1, n_actions):
            if q[r, a] > q[r, best]:
                best = a
        actions[r] = best
        draws[r] = rng.random()
    for r in rows:
        if draws[r] < epsilon:
            actions[r] = rng.integers(0, n_actions)


class Buffers(NamedTuple):
    """Arrays the compiled loop reads and writes, one row per env (see :func:`run_steps`)."""

    obs: np.ndarray  # s, float32 (n, d)
    actions: np.ndarray  # a, int64 (n,)
    new_obs: np.ndarray  # s' of the last step (the terminal observation where it ended)
    next_actions: np.ndarray  # a' drawn at s'
    rewards: np.ndarray  # r of the last step, as the VecEnv returns it (float32; the generic engine: float64)
    terminated: np.ndarray
    truncated: np.ndarray
    hit_wall: np.ndarray
    td_errors: np.ndarray  # delta of the last step, float64
    x: np.ndarray  # code and hidden activity of s (rows :n) and s' (rows n:)
    h: np.ndarray
    q: np.ndarray
    eta: np.ndarray  # the hidden net inputs of s' (rows of x[n:])
    carried_x: np.ndarray  # the pass on s kept from the step before (carry_forward, carrying, fused)
    carried_h: np.ndarray
    carried_q: np.ndarray
    ahead_x: np.ndarray  # carrying: the code of the next step's s' (the env stepped with a' before the update)
    steps: np.ndarray  # float32 alpha * delta
    norms: np.ndarray  # ||grad q(s, a)||^2 (normalize_step)
    draws: np.ndarray  # uniform draws of the epsilon-greedy choice

    @classmethod
    def allocate(
        cls,
        n_envs: int,
        obs_dim: int,
        n_inputs: int,
        n_hidden: int,
        n_actions: int,
        obs_dtype: Any = np.float32,
        reward_dtype: Any = np.float32,
    ) -> Buffers:
        f32 = np.float32
        return cls(
            obs=np.zeros((n_envs, obs_dim), obs_dtype),
            actions=np.zeros(n_envs, np.int64),
            new_obs=np.zeros((n_envs, obs_dim), obs_dtype),
            next_actions=np.zeros(n_envs, np.int64),
            rewards=np.zeros(n_envs, reward_dtype),
            terminated=np.zeros(n_envs, bool),
            truncated=np.zeros(n_envs, bool),
            hit_wall=np.zeros(n_envs, bool),
            td_errors=np.zeros(n_envs),
            x=np.zeros((2 * n_envs, n_inputs), f32),
            h=np.zeros((2 * n_envs, max(n_hidden, 1)), f32),
            q=np.zeros((2 * n_envs, n_actions), f32),
            eta=np.zeros((n_envs, max(n_hidden, 1)), f32),
            carried_x=np.zeros((n_envs, n_inputs), f32),
            carried_h=np.zeros((n_envs, max(n_hidden, 1)), f32),
            carried_q=np.zeros((n_envs, n_actions), f32),
            ahead_x=np.zeros((n_envs, n_inputs), f32),
            steps=np.zeros(n_envs, f32),
            norms=np.ones(n_envs),
            draws=np.zeros(n_envs),
        )


# inlined into the loops: a call passes the buffers' ~30 arrays with their reference counts, which
# measured 8-10 % of the Linear network's short steps
@njit(cache=True, inline="always")
def sarsa_delta(net, encoder, buffers, rng, settings, counters, s_ready, next_ready):
    """The first half of one step of Algorithm 1 for every env, once the envs have stepped:
    q(s, .) and q(s', .), a' chosen at s' before the update, delta and the step alpha delta.

    ``buffers`` holds the step's outcome (``new_obs`` = s', the terminal observation where an
    episode ended; ``rewards``; ``terminated``); ``s_ready``: the pass on s was made with the
    update of the step before (``carried_*``; so is it when ``counters[2]`` is set and the step
    keeps a pass: ``carry_forward`` or carrying, :func:`sarsa_apply`);
    ``next_ready``: so was the pass on s' (rows ``n:`` and ``eta``, :func:`sarsa_apply` with ``ahead``).

    :return: whether every TD error is finite (if not, nothing is to be updated)
    """
    gamma, lr_params, normalize = settings[0], settings[1], settings[8]
    b = buffers
    n = b.obs.shape[0]
    counters[0] += n
    progress_remaining = 1.0 - counters[0] / settings[4]
    lr = _schedule_value(lr_params, progress_remaining)

    # q(s, .) at the current weights (or carried from the last pass), q(s', .)
    if s_ready or (counters[2] != 0.0 and (settings[3] or settings[9])):
        b.x[:n], b.h[:n], b.q[:n] = b.carried_x, b.carried_h, b.carried_q
    else:
        q_values_into(net, encoder, b.obs, b.x[:n], b.h[:n], b.q[:n])
    if next_ready:
        pass  # the update of the step before made it
    elif settings[9]:  # carrying: the update needs the net inputs of s'
        forward_into(net, encoder, b.new_obs, b.x[n:], b.eta, b.h[n:], b.q[n:])
    else:  # the same pass without keeping them (measured faster on the Linear network's short steps)
        q_values_into(net, encoder, b.new_obs, b.x[n:], b.h[n:], b.q[n:])
    q_next = b.q[n:]
    _epsilon_greedy_into(q_next, counters[1], rng, np.arange(n), b.next_actions, b.draws)  # a' before the update

    if normalize:  # SARSA(normalize_step=True): alpha / ||grad q(s, a)||^2
        gradient_norms_into(net, b.x[:n], b.h[:n], b.actions, b.norms)
    finite = True
    for i in range(n):
        bootstrap = 0.0 if b.terminated[i] else 1.0
        delta = np.float64(b.rewards[i]) + gamma * bootstrap * np.float64(q_next[i, b.next_actions[i]])
        delta -= np.float64(b.q[i, b.actions[i]])
        b.td_errors[i] = delta
        finite = finite and np.isfinite(delta)
        b.steps[i] = np.float32(lr * delta / b.norms[i]) if normalize else np.float32(lr * delta)
    return finite


@njit(cache=True, inline="always")
def sarsa_apply(net, encoder, buffers, traces, settings, counters, last, ahead):
    """The second half of the step: the update; then, unless the step is the last of its
    stretch, the epsilon schedule and s', a' carried to the next step.

    With a hidden layer and neither traces nor ``carry_forward`` (``settings[9]``, "carrying"),
    the update also gives the pass on s' at the new weights (:func:`td_update_carrying`), kept as
    the next step's s (``carried_*``, ``counters[2]`` set). ``ahead``: the env has already
    stepped with a' (``obs`` holds s', ``new_obs`` the state after it), so the same pass over W1
    also makes the forward pass of the next step's s', into the rows of s' (``x[n:]``, ``eta``,
    ``h[n:]``, ``q[n:]``), which the update has read by then.

    :return: 1 when the Linear network's update made the pass on the next step's s
        (``carried_*``, read as ``s_ready``), else 0 (a carrying update keeps its pass through
        ``counters[2]``)
    """
    carry_forward, use_traces, trace_decay, replacing, carrying = (
        settings[3],
        settings[5],
        settings[6],
        settings[7],
        settings[9],
    )
    b = buffers
    n = b.obs.shape[0]
    abs_td, td_sum, td_steps = counters[3 : 3 + n], counters[3 + n : 3 + 2 * n], counters[3 + 2 * n : 3 + 3 * n]
    fused = 0
    if use_traces:  # SARSA(lambda): e = gamma lambda e + grad q(s, a); w += alpha delta e
        trace_update_into(net, traces, b.x[:n], b.h[:n], b.actions, b.steps, trace_decay, replacing)
    elif carrying:  # w += alpha delta grad q(s, a), with the passes at the new weights
        ahead_rows = n if ahead else 0
        for i in range(ahead_rows):
            encode_into(b.new_obs[i], encoder, b.ahead_x[i])
        td_update_carrying(
            net, b.x[:n], b.h[:n], b.actions, b.steps, b.x[n:], b.eta, b.carried_h,
            b.ahead_x[:ahead_rows], b.eta[:ahead_rows],
        )  # fmt: skip
        heads_into(net, b.carried_h, b.carried_h, b.carried_q)
        b.carried_x[:] = b.x[n:]
        counters[2] = 1.0
        if ahead:  # the next step's s' at the new weights, in the rows of s'
            b.x[n:] = b.ahead_x
            heads_into(net, b.eta, b.h[n:], b.q[n:])
    elif carry_forward or last:
        td_update_into(net, b.x[:n], b.h[:n], b.actions, b.steps)  # w += alpha delta grad q(s, a)
    else:  # the same update, and with it the pass on s' at the new weights: the next step's s
        td_update_then_forward(net, b.x[:n], b.h[:n], b.actions, b.steps, b.x[n:], b.carried_h, b.carried_q)
        b.carried_x[:] = b.x[n:]
        fused = 1
    for i in range(n):
        abs_td[i] += abs(b.td_errors[i])
        td_sum[i] += b.td_errors[i]
        td_steps[i] += 1
    if last:
        return fused
    # the rest of the step, as learn() does it: carry s', a' forward, epsilon schedule
    if carry_forward:
        _carry_next_pass(b, counters)
    _advance(b, settings, counters, ahead)
    return fused


@njit(cache=True, inline="always")
def _carry_next_pass(buffers, counters):
    """``carry_forward``: the pass on s' (at the weights before the update) is the next step's s."""
    b = buffers
    n = b.obs.shape[0]
    b.carried_x[:], b.carried_h[:], b.carried_q[:] = b.x[n:], b.h[n:], b.q[n:]
    counters[2] = 1.0


@njit(cache=True, inline="always")
def _advance(buffers, settings, counters, ahead):
    """The end of a step, as ``SARSA._finish_step`` ends it: the epsilon schedule at the new
    ``num_timesteps``; s' and a' become the next step's s and a (``ahead``: s already is)."""
    b = buffers
    eps_params = settings[2]
    if eps_params[0] >= 0:
        counters[1] = _schedule_value(eps_params, 1.0 - counters[0] / settings[4])
    if not ahead:
        b.obs[:] = b.new_obs
    b.actions[:] = b.next_actions


#: Columns of the episode records of :func:`run_steps`: the env, the stretch's step on which
#: the episode ended (1-based), ``num_timesteps`` after it, the episode's sum of |delta| and its
#: updates, its return and length, and whether it terminated (else the time limit truncated it).
EP_ENV, EP_STEP, EP_TIMESTEPS, EP_ABS_TD, EP_TD_STEPS, EP_RETURN, EP_LENGTH, EP_TERMINATED = range(8)
N_EPISODE_COLUMNS = 8


@njit(cache=True)
def _start_episodes(
    net, encoder, env, episodes, starts, env_generators, buffers, traces, use_traces, rng, counters, records, ended, t
):
    """What ``SARSA._finish_step`` does after the update of a step on which episodes ended, for a
    stretch that goes on through them: record each ended episode (``records[ended:]``), reset its
    env as its ``reset()`` would (:func:`~sb3_kwta.envs.array_vec_env.reset_env`, into ``new_obs``),
    zero its traces and sums, and draw its first action at the reset observation with the weights
    as they are now (the carried pass where one is kept: its rows of the reset states).

    :return: how many episodes ended
    """
    task, state, cell, params, table = env
    elapsed, returns = episodes[0], episodes[2]
    b = buffers
    n = b.obs.shape[0]
    abs_td, td_sum, td_steps = counters[3 : 3 + n], counters[3 + n : 3 + 2 * n], counters[3 + 2 * n : 3 + 3 * n]
    rows = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if not (b.terminated[i] or b.truncated[i]):
            continue
        rec = records[ended + k]
        rec[EP_ENV], rec[EP_STEP], rec[EP_TIMESTEPS] = i, t + 1, counters[0]
        rec[EP_ABS_TD], rec[EP_TD_STEPS] = abs_td[i], td_steps[i]
        rec[EP_RETURN], rec[EP_LENGTH], rec[EP_TERMINATED] = returns[i], elapsed[i], b.terminated[i]
        abs_td[i] = td_sum[i] = td_steps[i] = 0.0
        reset_env(task, i, state, cell, params, table, starts, env_generators[i], b.new_obs[i])
        elapsed[i], returns[i] = 0, 0.0
        if use_traces:  # an episode's traces end with it
            e1, eb1, e2, eb2 = traces
            e1[i], eb1[i], e2[i], eb2[i] = 0.0, 0.0, 0.0, 0.0
        rows[k] = i
        k += 1
    rows = rows[:k]
    # a pass on s is kept: its rows of the new episodes at the new weights; else the rows of s'
    # are free (the next step makes the pass on s anew)
    kept = counters[2] != 0.0
    x, h, q_start = (b.carried_x, b.carried_h, b.carried_q) if kept else (b.x[n:], b.h[n:], b.q[n:])
    for i in rows:
        q_values_into(net, encoder, b.new_obs[i : i + 1], x[i : i + 1], h[i : i + 1], q_start[i : i + 1])
    _epsilon_greedy_into(q_start, counters[1], rng, rows, b.next_actions, b.draws)  # Algorithm 1's "choose a"
    return k


@njit(cache=True)
def sarsa_update(net, encoder, buffers, traces, rng, settings, counters, s_ready, stop):
    """One step's :func:`sarsa_delta` and :func:`sarsa_apply` (the env does not step ahead);
    ``stop``: the stretch ends after this step (an episode ended or the step limit); it also
    ends at ``total_timesteps``.

    :return: -1 when a TD error is not finite (nothing updated), else :func:`sarsa_apply`'s
    """
    if not sarsa_delta(net, encoder, buffers, rng, settings, counters, s_ready, False):
        return -1
    return sarsa_apply(net, encoder, buffers, traces, settings, counters, stop or counters[0] >= settings[4], False)


@njit(cache=True)
def _why_stop(status, any_done, steps_taken, num_timesteps, total_timesteps, max_steps):
    """Why a stretch stops after its ``steps_taken``-th step (``status``: :func:`sarsa_update`'s), or :data:`GO_ON`."""
    if status < 0:
        return DIVERGED
    if any_done:
        return EPISODE_END
    if num_timesteps >= total_timesteps:
        return TOTAL_REACHED
    if steps_taken == max_steps:
        return STEP_LIMIT
    return GO_ON


@njit(cache=True)
def run_steps(
    env,
    episodes,
    starts,
    env_generators,
    net,
    encoder,
    buffers,
    traces,
    generators,
    settings,
    counters,
    max_steps,
    records,
    pass_episodes,
):
    """Up to ``max_steps`` SARSA steps of all envs: ``(steps taken, why it stopped, episodes passed)``.

    :param env: ``ArrayVecEnv.engine_arrays()``, stepped in place
    :param episodes: ``(elapsed_steps, max_steps, episode_returns)`` of the VecEnv, in place
    :param starts: the puddle world's start cells (``ArrayVecEnv.engine_resets()``), for the
        episodes the stretch starts itself
    :param env_generators: each env's ``np_random`` (``ArrayVecEnv.engine_resets()``) as a numba
        typed list: passed in a tuple it would cost ~40 us of typing per call
    :param net: ``ClosedFormNet.arrays`` (views of the policy's parameters, updated in place)
    :param encoder: ``ClosedFormNet.encoder``
    :param buffers: :class:`Buffers`
    :param traces: SARSA(lambda)'s traces (``ClosedFormNet.new_traces``), used with ``use_traces``
    :param generators: a numba typed list of the algorithm's generator (one object to unbox)
    :param settings: ``(gamma, lr schedule, epsilon schedule or kind -1 for none, carry_forward,
        total_timesteps, use_traces, trace_decay, replacing, normalize_step, carrying)``
        (carrying: :func:`sarsa_apply`'s; then the env steps with a' before the update, so that one
        pass over W1 makes the update and the next forward pass)
    :param counters: float64 ``[num_timesteps, epsilon, has_carried, abs_td_sum..., td_sum...,
        td_steps...]``, updated in place (per-env episode sums after the first three)
    :param max_steps: most steps to take
    :param records: float64 ``(rows, N_EPISODE_COLUMNS)``: the episodes the stretch passed
        through (:func:`_start_episodes`), for ``learn()`` to book in order
    :param pass_episodes: how many episode ends the stretch may go on through (0: it stops at the
        first, as at every one when a callback acts on episode ends); it stops at the step on
        which more would end
    """
    total_timesteps, carrying = settings[4], settings[9]
    rng = generators[0]
    b = buffers
    n = b.obs.shape[0]
    pass_episodes = min(pass_episodes, records.shape[0])
    s_ready = False  # the pass on s was made with the update of the step before (fused)
    ahead = False  # the env has stepped already, with a' during the step before (carrying)
    any_done = False
    ended = 0  # episodes the stretch went on through
    for t in range(max_steps):
        if not ahead:
            any_done = _step_envs(env, episodes, b, b.actions)
        if not sarsa_delta(net, encoder, b, rng, settings, counters, s_ready, ahead):
            return t + 1, DIVERGED, ended
        at_end = t + 1 == max_steps or counters[0] >= total_timesteps
        passing = False
        if any_done and not at_end:
            n_done = 0
            for i in range(n):
                if b.terminated[i] or b.truncated[i]:
                    n_done += 1
            passing = ended + n_done <= pass_episodes
        stop = at_end or (any_done and not passing)
        ahead = carrying and not stop and not any_done
        if ahead:  # a' depends only on q(s', .) at the old weights: step with it before the update
            b.obs[:] = b.new_obs
            any_done = _step_envs(env, episodes, b, b.next_actions)
        status = sarsa_apply(net, encoder, b, traces, settings, counters, stop or passing, ahead)
        if stop:
            return t + 1, _why_stop(status, any_done, t + 1, counters[0], total_timesteps, max_steps), ended
        s_ready = status == 1
        if passing:  # the rest of sarsa_apply's step, with the new episodes' starts in it
            s_ready = False
            if settings[3]:
                _carry_next_pass(b, counters)
            ended += _start_episodes(
                net,
                encoder,
                env,
                episodes,
                starts,
                env_generators,
                b,
                traces,
                settings[5],
                rng,
                counters,
                records,
                ended,
                t,
            )
            _advance(b, settings, counters, False)
            any_done = False
    return max_steps, STEP_LIMIT, ended


@njit(cache=True, inline="always")
def _step_envs(env, episodes, buffers, actions):
    """Every env's step with ``actions`` into the buffers' ``new_obs``, ``rewards``,
    ``terminated``, ``truncated`` and ``hit_wall``; returns whether an episode ended."""
    task, state, cell, params, table = env
    elapsed, step_limit, returns = episodes
    b = buffers
    any_done = False
    for i in range(b.obs.shape[0]):
        reward, terminated, hit_wall = step_env(task, i, actions[i], state, cell, params, table, b.new_obs[i])
        elapsed[i] += 1
        returns[i] += reward
        b.rewards[i] = np.float32(reward)
        b.terminated[i], b.hit_wall[i] = terminated, hit_wall
        b.truncated[i] = not terminated and elapsed[i] >= step_limit[i]
        any_done = any_done or terminated or b.truncated[i]
    return any_done


#: The generic engines in a run, by id: object mode can only reach a global.
RUNNING_ENGINES: dict[int, Any] = {}


def _step_running_env(key: int) -> bool:
    """Step the VecEnv of the running generic engine ``key`` (:meth:`GenericEngine.step_env`)."""
    return RUNNING_ENGINES[key].step_env()


@njit(cache=True)
def run_generic_steps(key, net, encoder, buffers, traces, generators, settings, counters, max_steps):
    """:func:`run_steps` for an env stepped in Python: each step leaves compiled code only for
    the VecEnv's ``step`` (:func:`_step_running_env`, in numba's object mode); the rest of it is
    :func:`sarsa_update`. Arguments as :func:`run_steps`'s (``key``: the generic engine)."""
    total_timesteps = settings[4]
    rng = generators[0]
    b = buffers
    s_ready = False  # the pass on s was made with the update of the step before (fused)
    for t in range(max_steps):
        with numba.objmode(any_done="boolean"):
            any_done = _step_running_env(key)  # reads b.actions, writes b.new_obs, b.rewards, b.terminated
        status = sarsa_update(net, encoder, b, traces, rng, settings, counters, s_ready, any_done or t + 1 == max_steps)
        why = _why_stop(status, any_done, t + 1, counters[0], total_timesteps, max_steps)
        if why != GO_ON:
            return t + 1, why
        s_ready = status == 1
    return max_steps, STEP_LIMIT
