"""The study's runs as Ray tasks: on an embedded local Ray, or on a Ray cluster.

:class:`RayExecutor` is a :class:`concurrent.futures.Executor` that
:func:`sb3_kwta.paper.runner.run_study` uses in place of its local process pool
(``run_study(..., executor=RayExecutor(...))``; on the command line
``python -m sb3_kwta reproduce --backend ray [--ray-address ADDRESS]``). Everything
else is the study's: which runs are still to do, the run folders
``<out>/runs/<task>/<agent>/seed<k>/`` with ``result.json`` written last as each run
finishes (so an interrupted study resumes), and ``failed.txt`` for a run that failed.

- Where: without an address the first run starts a Ray on this machine with one CPU
  per worker and shuts it down at the end; with ``address`` (``"auto"``, ``"host:6379"``,
  or ``"ray://host:10001"``, which needs ``ray[client]``) it joins that cluster. Every
  node needs this package (a source checkout, for ``hyperparams/``) installed alike.
- Files: a task on the driver's own node writes its run folder in place; a task on
  another node runs in a scratch folder and sends the folder back, which the driver
  unpacks into the same place (``result.json`` last), so no shared filesystem is needed.
  A paused run (a staged budget's, with a ``checkpoint.zip``) takes its folder with it.
- Failures: a run that raises, or whose worker dies, is retried ``max_retries`` times
  by Ray; then its error (with the remote traceback) is the future's exception, which
  the study reports and records in ``failed.txt``. No run is dropped silently.

Ray is the optional extra ``pip install sb3-kwta[ray]``; it is imported only when a run
is submitted. :func:`make_executor` falls back to the local pool, with a one-line
message, when it is missing.
"""

from __future__ import annotations

import io
import os
import tarfile
import tempfile
from collections.abc import Callable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from sb3_kwta.errors import UserError, one_line

__all__ = ["BACKENDS", "RayExecutor", "make_executor", "ray_available"]

BACKENDS = ("local", "ray")

#: A run is one study run: ``fn(spec, out)`` writes ``spec.folder(out)`` and returns its result.
RunFunction = Callable[[Any, str], dict[str, Any]]


def ray_available() -> bool:
    """Whether Ray can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def make_executor(
    backend: str = "local", address: str | None = None, workers: int | None = None, max_retries: int = 2
) -> Executor | None:
    """
    The executor of ``--backend``/``--ray-address``; ``None`` means the study's local pool.

    :param backend: ``"local"`` or ``"ray"``; an ``address`` implies ``"ray"``
    :param address: a Ray cluster address; None starts a local Ray
    :param workers: CPUs of the local Ray (default: all cores); ignored on a cluster
    :param max_retries: retries of a failed run before it is reported
    :return: a :class:`RayExecutor`, or None for the local process pool
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "local" and address is None:
        return None
    if not ray_available():
        if address is not None:
            raise SystemExit(f"--ray-address {address} needs Ray: pip install 'sb3-kwta[ray]'")
        print("Ray is not installed (pip install 'sb3-kwta[ray]'): running on the local process pool")
        return None
    return RayExecutor(address=address, num_cpus=workers, max_retries=max_retries)


def _pack(folder: Path) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(folder, arcname=".")
    return buffer.getvalue()


def _unpack(archive: bytes, folder: Path) -> None:
    """Unpack a run folder in place, its ``result.json`` last and atomically; a run that came
    back finished (without a checkpoint) drops the checkpoint it was paused with, as it would
    have in place."""
    folder.mkdir(parents=True, exist_ok=True)
    result_json = None
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        members = []
        for member in tar.getmembers():
            if Path(member.name).name == "result.json" and Path(member.name).parent == Path("."):
                result_json = tar.extractfile(member).read()
            else:
                members.append(member)
        tar.extractall(folder, members=members, filter="data")
    if result_json is not None:
        tmp = folder / "result.json.tmp"
        tmp.write_bytes(result_json)
        os.replace(tmp, folder / "result.json")
        if not any(Path(m.name) == Path("checkpoint.zip") for m in members):
            (folder / "checkpoint.zip").unlink(missing_ok=True)


def _run_task(
    fn: RunFunction, spec: Any, out: str, driver_node: str, ship_files: bool | None, inbound: bytes | None, *args: Any
):
    """One run inside a Ray worker: ``(result, None)`` in place, or ``(result, archive)``.

    ``inbound`` is the run folder of a paused run (its checkpoint), for a worker that runs in a
    scratch folder; ``args`` go on to ``fn`` (e.g. the episode count a staged run pauses at)."""
    import ray

    if ship_files is None:
        ship_files = ray.get_runtime_context().get_node_id() != driver_node
    if not ship_files:
        return fn(spec, out, *args), None
    with tempfile.TemporaryDirectory(prefix="sb3_kwta_run_") as scratch:
        if inbound is not None:
            _unpack(inbound, spec.folder(Path(scratch)))
        result = fn(spec, scratch, *args)
        return result, _pack(spec.folder(Path(scratch)))


class RayExecutor(Executor):
    """
    Runs study runs as Ray tasks, one CPU each: ``submit(run_one, spec, out[, stop_at_episodes])``.

    :param address: Ray cluster address; None starts a local Ray on the first submit
    :param num_cpus: CPUs of that local Ray (default: all cores)
    :param max_retries: retries of a run that raised or whose worker died
    :param ship_files: send run folders back to the driver: None (default) only for
        tasks on other nodes, True always (tests the cluster path on one machine)
    """

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = 2,
        ship_files: bool | None = None,
    ) -> None:
        self.address, self.num_cpus, self.max_retries, self.ship_files = address, num_cpus, max_retries, ship_files
        self._started_ray = False
        self._task = None
        self._driver_node = ""
        self._pending: list[Any] = []

    def _connect(self) -> None:
        import ray

        if not ray.is_initialized():
            if self.address is None:
                ray.init(num_cpus=self.num_cpus or os.cpu_count(), include_dashboard=False)
                self._started_ray = True
            else:
                try:
                    ray.init(address=self.address)
                except Exception as error:  # ray's ConnectionError, its AuthenticationError, a bad address
                    raise UserError(
                        f"--ray-address {self.address}: no Ray cluster to join: {one_line(error)}"
                    ) from error
        self._driver_node = ray.get_runtime_context().get_node_id()
        self._task = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=True)(_run_task)

    def submit(self, fn: RunFunction, /, *args: Any, **kwargs: Any) -> Future:
        """
        Start one run; the future's result is ``fn``'s, once its folder is in place.

        :param fn: the run, e.g. :func:`sb3_kwta.paper.runner.run_one`
        :param args: ``(spec, out, *rest)``: the run's spec (with ``folder(out)``), the study
            folder, and what else ``fn`` takes (``run_one``: the episode count to pause at)
        :return: a future of the run's result
        """
        spec, out, *rest = args
        if self._task is None:
            self._connect()
        folder = spec.folder(Path(out))
        # a paused run resumes from its checkpoint, also on a node that runs it in a scratch folder
        inbound = _pack(folder) if self.ship_files is not False and (folder / "checkpoint.zip").exists() else None
        ref = self._task.remote(fn, spec, str(out), self._driver_node, self.ship_files, inbound, *rest)
        self._pending.append(ref)
        future: Future = Future()
        future.set_running_or_notify_cancel()

        def finish(done: Future) -> None:
            try:
                result, archive = done.result()
                if archive is not None:
                    _unpack(archive, spec.folder(Path(out)))
            except BaseException as exc:  # the run's own error (RayTaskError keeps its type and traceback)
                future.set_exception(exc)
            else:
                future.set_result(result)

        ref.future().add_done_callback(finish)
        return future

    def capacity(self) -> int:
        """The Ray cluster's CPUs (connecting first): how many runs train at once."""
        if self._task is None:
            self._connect()
        import ray

        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Cancel runs still in flight (an interrupted study) and stop the Ray this executor started."""
        if self._task is None:
            return
        import ray

        if self._pending:
            _, not_ready = ray.wait(self._pending, num_returns=len(self._pending), timeout=0)
            for ref in not_ready:
                ray.cancel(ref, force=True)
        self._pending = []
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False
        self._task = None
