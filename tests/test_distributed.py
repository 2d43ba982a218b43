"""The study on Ray: same results as the local pool, failures retried then reported."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from sb3_kwta.paper.budgets import BUDGETS, Budget, RunSpec, TaskBudget, plan  # noqa: E402
from sb3_kwta.paper.distributed import RayExecutor, make_executor  # noqa: E402
from sb3_kwta.paper.runner import run_study  # noqa: E402

TINY = BUDGETS["tiny"]  # puddle world, SARSA Linear and kWTA, 2 seeds x 5 episodes
KWTA_ONLY = ["sarsa-kwta"]  # 2 runs: enough to compare, short enough for CI


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False)
    # the attempt-counting run below lives in this test module, which workers cannot import
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.shutdown()


def results(out: Path) -> dict[str, dict]:
    found = {}
    for path in sorted(out.glob("runs/*/*/seed*/result.json")):
        result = json.loads(path.read_text())
        result.pop("wall_time_s")
        found[str(path.relative_to(out))] = result
    return found


def files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


def failing_run(spec: RunSpec, out: str) -> dict:
    attempts = Path(out) / "attempts.txt"
    with open(attempts, "a") as f:
        f.write("attempt\n")
    raise RuntimeError(f"run {spec.agent}/seed{spec.seed} broke")


def test_without_ray_or_backend_the_study_uses_its_local_pool():
    assert make_executor("local") is None
    assert isinstance(make_executor("ray"), RayExecutor)
    with pytest.raises(ValueError, match="backend"):
        make_executor("dask")


def test_tiny_study_on_local_ray_gives_the_local_pool_s_per_run_results_and_resumes(local_ray, tmp_path, capsys):
    run_study(TINY, tmp_path / "local", workers=2, agents=KWTA_ONLY, progress=False)
    # ship_files=True: every run takes the path of a task on another node (scratch folder sent back)
    executor = RayExecutor(max_retries=1, ship_files=True)
    run_study(TINY, tmp_path / "ray", agents=KWTA_ONLY, progress=False, executor=executor)

    local, on_ray = results(tmp_path / "local"), results(tmp_path / "ray")
    assert len(local) == len(plan(TINY, agents=KWTA_ONLY)) == 2
    assert on_ray == local
    for spec in plan(TINY, agents=KWTA_ONLY):
        assert files(spec.folder(tmp_path / "ray")) == files(spec.folder(tmp_path / "local"))
        assert (spec.folder(tmp_path / "ray") / "model.zip").is_file()

    capsys.readouterr()
    run_study(TINY, tmp_path / "ray", agents=KWTA_ONLY, progress=False, executor=RayExecutor())
    assert "0 to run" in capsys.readouterr().out


def test_a_run_that_raises_is_retried_then_reported_failed_with_its_error(local_ray, tmp_path, capsys):
    bad = Budget(
        "bad",
        "gamma out of range",
        {
            "puddle_world": TaskBudget(("sarsa-kwta",), seeds=1, n_episodes=2, hyperparams={"gamma": 2.0}),
        },
    )
    executor = RayExecutor(max_retries=1)
    run_study(bad, tmp_path, progress=False, executor=executor)
    (spec,) = plan(bad)
    failed = (spec.folder(tmp_path) / "failed.txt").read_text()
    assert "gamma must lie in [0, 1], got 2.0" in failed
    assert "failed" in capsys.readouterr().out
    assert not (spec.folder(tmp_path) / "result.json").exists()

    executor = RayExecutor(max_retries=2)
    with executor:
        future = executor.submit(failing_run, spec, str(tmp_path))
        with pytest.raises(RuntimeError, match="run sarsa-kwta/seed0 broke"):
            future.result(timeout=60)
    assert (tmp_path / "attempts.txt").read_text().count("attempt") == 3  # 1 + max_retries


def test_a_staged_study_on_ray_pauses_resumes_and_ends_like_the_local_pool(local_ray, tmp_path, capsys):
    # two rounds: both runs to 3 episodes, then to their end; on Ray every run's folder takes the
    # path of another node, so its checkpoint must travel to the worker and back
    staged = Budget(
        "staged",
        "two rounds",
        {
            "puddle_world": TaskBudget(("sarsa-kwta",), seeds=2, n_episodes=6, checkpoint_every=200),
        },
        rounds=[("puddle_world", ("sarsa-kwta",), 3), ("puddle_world", ("sarsa-kwta",), None)],
    )
    run_study(staged, tmp_path / "local", workers=2, progress=False)
    capsys.readouterr()
    run_study(staged, tmp_path / "ray", progress=True, executor=RayExecutor(max_retries=0, ship_files=True))
    log = capsys.readouterr().out
    assert log.count("partial, 3 episodes") == 2  # each run paused at the first round's count
    local, on_ray = results(tmp_path / "local"), results(tmp_path / "ray")
    assert len(local) == 2 and on_ray == local
    for spec in plan(staged):
        assert files(spec.folder(tmp_path / "ray")) == files(spec.folder(tmp_path / "local"))


def reads_its_checkpoint(spec: RunSpec, out: str, stop: int | None) -> dict:
    return {"checkpoint": (spec.folder(Path(out)) / "checkpoint.zip").read_text(), "stop": stop, "out": out}


def test_a_paused_runs_checkpoint_goes_to_a_worker_in_a_scratch_folder(local_ray, tmp_path):
    (spec,) = plan(Budget("one", "one run", {"puddle_world": TaskBudget(("sarsa-kwta",), seeds=1, n_episodes=6)}))
    folder = spec.folder(tmp_path)
    folder.mkdir(parents=True)
    (folder / "checkpoint.zip").write_text("paused at episode 3")
    with RayExecutor(max_retries=0, ship_files=True) as executor:
        got = executor.submit(reads_its_checkpoint, spec, str(tmp_path), 3).result(timeout=60)
    assert got["checkpoint"] == "paused at episode 3" and got["stop"] == 3
    assert got["out"] != str(tmp_path)  # it did run in a scratch folder


def test_a_ray_address_without_a_cluster_is_one_line_naming_the_option(monkeypatch):
    from sb3_kwta.errors import UserError
    from sb3_kwta.paper.distributed import RayExecutor

    def no_cluster(*args, **kwargs):
        raise ConnectionError("Could not find any running Ray instance at nowhere:1")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", no_cluster)
    with pytest.raises(UserError) as info:
        RayExecutor(address="nowhere:1")._connect()
    assert str(info.value) == (
        "--ray-address nowhere:1: no Ray cluster to join: Could not find any running Ray instance at nowhere:1"
    )
