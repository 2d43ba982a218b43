"""One runner for every study: one run (:func:`run_one`), one scheduler (:func:`run_stages`).

A study is data (:mod:`sb3_kwta.paper.budgets`; the ablation's stages,
:func:`sb3_kwta.paper.ablation.plan_stage`): a list of runs, each of which knows its folder,
its config, its options for :func:`~sb3_kwta.paper.experiment.train_run`, the fields that name
it in ``result.json`` and how its finished folder is scored (:class:`Run`). :func:`run_one`
trains and scores one run in a worker process; :func:`run_stages` hands runs to the workers,
in order, each run's next stage once its previous one has ended. :func:`run_study` runs a
budget: every run to its end, or, for a budget with rounds (the control study), stage by stage.

Every run's folder gets ``result.json`` (written last, atomically) when it finishes, so a crash
loses at most the runs in flight and a rerun skips every run that has one. A run whose network
diverges is a result (``status: diverged``), not a crash; a run that crashes gets ``failed.txt``
and is retried by the next call.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from sb3_kwta.paper.budgets import CONTROL_AGENTS, Budget, plan
from sb3_kwta.strict_json import plain, write_json


class Run(Protocol):
    """What :func:`run_one` asks of a run (:class:`~sb3_kwta.paper.budgets.RunSpec`,
    :class:`~sb3_kwta.paper.ablation.AblationRun`)."""

    n_episodes: int | None
    failed_scores: dict[str, Any]  #: the scores of a run whose network diverged

    def folder(self, out: Path) -> Path: ...

    def config(self) -> dict[str, Any]: ...

    def train_options(self, stop_at_episodes: int | None) -> dict[str, Any]: ...

    def record(self) -> dict[str, Any]: ...

    def score(self, folder: Path, config: dict[str, Any], out: Path) -> dict[str, Any]: ...


def run_one(run: Run, out: str | Path, stop_at_episodes: int | None = None) -> dict[str, Any]:
    """Train, score and write ``result.json`` for one run (in a worker process).

    A run with a checkpoint resumes from it; with ``stop_at_episodes`` it pauses there (status
    ``partial``, no ``result.json``). A run that finished after the queue was made (e.g. by
    another process on the same folder) is not trained again: its ``result.json`` is returned;
    one whose training ended but whose ``result.json`` is missing is scored again, not retrained.
    """
    import torch

    from sb3_kwta.paper.experiment import run_folder_state, train_run

    out = Path(out)
    folder = run.folder(out)
    if (folder / "result.json").exists():
        return json.loads((folder / "result.json").read_text())
    torch.set_num_threads(1)
    config = run.config()
    if run_folder_state(folder)[0] == "finished":  # trained, but its result was lost: score only
        summary = json.loads((folder / "summary.json").read_text())
    else:
        summary = train_run(config, folder, **run.train_options(stop_at_episodes))
    result: dict[str, Any] = {**run.record(), **summary}
    if summary["status"] == "partial":
        return result
    result.update(run.score(folder, config, out) if summary["status"] == "ok" else run.failed_scores)
    write_json(folder / "result.json", result)
    return plain(result)  # as result.json holds it (undefined numbers as None)


# ------------------------------------------------------------------------- the scheduler
@contextmanager
def workers_end_with_the_study() -> Iterator[None]:
    """On SIGTERM (``kill``, a session's end) terminate the pool's worker processes, then exit.

    A spawned worker outlives a killed parent and goes on with the runs already handed to it,
    so a restarted study would train the same run folder twice at once. Checkpoints are written
    atomically, so a worker terminated mid-run resumes from its last one.
    """

    def stop(signum: int, frame: Any) -> None:
        for child in multiprocessing.active_children():
            child.terminate()
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def record_failure(folder: Path, exc: BaseException) -> None:
    """A run that crashed: its traceback in ``failed.txt`` (no ``result.json``, so a rerun retries it)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "failed.txt").write_text("".join(traceback.format_exception(exc)))
    print(f"run {folder} failed: {exc!r}")


def run_state(run: Run, out: Path) -> tuple[bool, int]:
    """``(finished, training episodes so far)`` of a run folder."""
    folder = run.folder(out)
    if (folder / "result.json").exists():
        return True, -1
    summary = folder / "summary.json"
    if summary.exists() and (folder / "checkpoint.zip").exists():
        return False, int(json.loads(summary.read_text()).get("episodes", 0))
    return False, 0


#: One stage of a run: ``(round, run, episodes to train it to or None for its end)``.
Stage = tuple[int, Run, int | None]


def run_stages(
    stages: list[Stage],
    out: Path,
    workers: int,
    executor: Executor | None = None,
    progress: bool = True,
    round_titles: list[str] | None = None,
    fresh_processes: bool = False,
    job: Callable[..., dict[str, Any]] | None = None,
) -> list[dict]:
    """Run every stage; returns the results of the runs that ended (not the pauses).

    Stages start in list order, a run's next stage when its previous one has ended; a free
    worker takes the first stage whose run is not training, so a round may begin while an
    earlier round's last runs finish, and no worker sits idle. A stage whose run has finished,
    or has trained that many episodes already, is skipped. At most ``workers`` stages are in
    flight (an executor with a ``capacity()``, such as
    :class:`~sb3_kwta.paper.distributed.RayExecutor`: that many), so the order holds on a cluster
    too. The local pool (``fresh_processes``: a new process per stage, for the big networks of
    the control study) is remade if a worker dies; that stage is recorded as failed, as any
    crash is, and a rerun retries it.

    :param executor: replaces the local process pool: it gets
        ``submit(run_one, run, out, stop_at_episodes)`` per stage (it is not shut down here)
    :param round_titles: printed when a round's first stage starts
    :param job: the function a stage runs (default :func:`run_one`)
    """
    job = job or run_one
    n_runs = len({id(run) for _, run, _ in stages})

    def local_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=max(1, min(workers, n_runs)),
            mp_context=multiprocessing.get_context("spawn"),
            max_tasks_per_child=1 if fresh_processes else None,
        )

    own_executor = executor is None
    pool = local_pool() if own_executor else executor
    in_flight = pool.capacity() if callable(getattr(pool, "capacity", None)) else workers
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_runs, unit="run", desc="study", dynamic_ncols=True)
    results: list[dict] = []
    running: dict[Future, tuple[Run, Executor]] = {}
    announced: set[int] = set()
    todo = list(stages)
    try:
        with workers_end_with_the_study():
            while todo or running:
                for stage in list(todo):
                    if len(running) >= in_flight:
                        break
                    r, run, episodes = stage
                    if any(run == busy for busy, _ in running.values()):
                        continue  # its earlier stage is training; this one waits for it
                    todo.remove(stage)
                    finished, so_far = run_state(run, out)
                    if finished or (episodes is not None and so_far >= episodes):
                        continue
                    if round_titles and r not in announced:
                        announced.add(r)
                        print(round_titles[r], flush=True)
                    stop = episodes if episodes is not None and run.n_episodes and episodes < run.n_episodes else None
                    running[pool.submit(job, run, str(out), stop)] = (run, pool)
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    run, its_pool = running.pop(future)
                    name = "/".join(run.folder(Path()).parts[1:])
                    try:
                        res = future.result()
                    except Exception as exc:  # one run's crash: record it, keep going, retry on rerun
                        record_failure(run.folder(out), exc)
                        if own_executor and isinstance(exc, BrokenProcessPool) and its_pool is pool:
                            pool.shutdown(wait=False, cancel_futures=True)
                            pool = local_pool()  # a worker died (killed, out of memory): go on with a new pool
                        continue
                    if res.get("status") != "partial":
                        results.append(res)
                    if bar is not None:
                        bar.write(
                            f"  {name}: {res.get('status')}, {res.get('episodes')} episodes, "
                            f"{res.get('wall_time_s', 0):.0f} s"
                        )
                        if res.get("status") != "partial":
                            bar.update(1)
    finally:
        if own_executor:
            pool.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
    return results


# ----------------------------------------------------------------------------- a budget
def interleaved(specs: list) -> list:
    """Seed-major order, the agents of one seed together: partial results cover every agent."""
    order = {a: i for i, a in enumerate(CONTROL_AGENTS)}
    return sorted(specs, key=lambda s: (s.seed, order.get(s.agent, 99)))


def record_call(path: Path, call: dict[str, Any]) -> None:
    """Write ``study.json``; a later call on the same budget that runs other seeds, tasks or
    agents (e.g. more acrobot seeds) is added to its ``"extended"`` list instead of replacing it."""
    previous = json.loads(path.read_text()) if path.exists() else None
    if previous is not None and previous.get("budget") == call["budget"]:
        keys = ("seeds", "tasks", "agents", "engine")
        if all(previous.get(k) == call[k] for k in keys):
            return
        extension = {k: call[k] for k in (*keys, "n_runs")}
        if extension not in previous.setdefault("extended", []):
            previous["extended"].append(extension)
        call = previous
    write_json(path, call)


def run_study(
    budget: Budget,
    out: str | Path,
    workers: int | None = None,
    seeds: int | None = None,
    tasks: list[str] | None = None,
    agents: list[str] | None = None,
    progress: bool = True,
    executor: Executor | None = None,
    engine: str | None = None,
) -> list[dict]:
    """Run every not yet finished run of ``budget`` on ``workers`` processes (default: all cores).

    A budget without rounds trains each run to its end, in :func:`~sb3_kwta.paper.budgets.plan`'s
    order. A budget with :attr:`~sb3_kwta.paper.budgets.Budget.rounds` (the control study) trains
    its runs stage by stage: every run of a round to the round's episode count, seed-major (see
    :func:`run_stages`). ``executor`` replaces the local process pool (e.g.
    :class:`sb3_kwta.paper.distributed.RayExecutor`) and is shut down at the end.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = plan(budget, seeds, tasks, agents, engine)
    call = {
        "budget": budget.name,
        "description": budget.description,
        "n_runs": len(specs),
        "seeds": seeds,
        "tasks": tasks,
        "agents": agents,
        "engine": engine,
    }
    finished = {spec for spec in specs if run_state(spec, out)[0]}
    where = ""
    if budget.rounds is None:
        stages: list[Stage] = [(0, spec, None) for spec in specs]
        titles = None
    else:
        call["rounds"] = budget.rounds
        specs = interleaved(specs)
        stages = [
            (r, spec, episodes)
            for r, (task, round_agents, episodes) in enumerate(budget.rounds)
            for spec in specs
            if spec.task == task and spec.agent in round_agents
        ]
        titles = [
            f"round {r + 1}/{len(budget.rounds)}: {task}, runs to {episodes if episodes is not None else 'the end'}"
            for r, (task, _, episodes) in enumerate(budget.rounds)
        ]
        where = f", in {len(budget.rounds)} rounds"
    record_call(out / "study.json", call)
    print(
        f"{len(specs)} runs, {len(finished)} already finished, {len(specs) - len(finished)} to run{where}", flush=True
    )
    stages = [stage for stage in stages if stage[1] not in finished]
    if not stages:
        return []
    with executor if executor is not None else contextlib.nullcontext():
        return run_stages(
            stages,
            out,
            workers=workers or os.cpu_count() or 1,
            executor=executor,
            progress=progress,
            round_titles=titles,
            fresh_processes=budget.rounds is not None,
        )
