"""Where the runs of a reproduction execute: in this process, in local worker processes, or on Ray.

Every backend has one job: take runs from an iterable, execute them, and hand back each one as it
finishes (:class:`Finished`: the result, its wall time, the environment it ran in and the
fingerprint of the code that ran it). It pulls the next run only when it has a free slot, so the
runner, which claims each run as the backend pulls it (:func:`cnaplib.experiments.runner.reproduce`),
holds claims only on runs that are executing or about to. Skipping, claiming and writing stay in
the runner, the same for every backend; a worker only computes.

* :class:`Serial`: one run at a time in this process (``--jobs 1``, the default);
* :class:`LocalPool`: ``--jobs N`` worker processes (forkserver, never fork: a forked child would
  inherit the flocks that claim runs), one torch thread each;
* :class:`RayCluster`: ``--ray [ADDRESS]``, one Ray task per run, on a local cluster started for
  the call or on an existing one, to which the library is shipped with the tasks.

Ray is imported only by :class:`RayCluster`.
"""

from __future__ import annotations

import concurrent.futures
import functools
import logging
import multiprocessing
import os
import platform
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from ..devices import DEVICE_ENV, current_device, resolve_device
from .provenance import LIBRARY_DIR, source_fingerprint
from .registry import RunSpec, get_experiment

LOCAL_RAY = "local"
"""``--ray`` with no address: a Ray cluster on this machine, started for the call and shut down after"""
RAY_ADDRESS = re.compile(r"auto|local|(ray://)?[A-Za-z0-9._-]+:\d{1,5}")
"""what ``--ray`` accepts: auto (the cluster ``ray start`` made here), local, HOST:PORT, ray://HOST:PORT"""
RAY_OBJECT_STORE_BYTES = 100 * 1024**2
"""a local cluster's object store: results are small JSON-like dicts, so Ray's default (30% of RAM) is waste"""


@dataclass
class Finished:
    """One run, executed."""

    run: RunSpec
    result: dict
    """what the experiment's ``execute`` returned"""
    seconds: float
    """its wall time, measured where it ran"""
    environment: dict
    """the software and the device it ran on (:func:`run_environment`)"""
    fingerprint: str | None
    """the library fingerprint of the process that ran it (None: this very process)"""


def check_jobs(jobs: int | None) -> int | None:
    """``jobs`` if it is None or an integer >= 1, else ValueError naming it."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs (--jobs) must be an integer >= 1 (worker processes), got {jobs!r}")
    return jobs


def check_ray_address(address: str | None) -> str | None:
    """``address`` if it is None or one that ``--ray`` accepts (:data:`RAY_ADDRESS`), else ValueError."""
    if address is not None and not (isinstance(address, str) and RAY_ADDRESS.fullmatch(address)):
        raise ValueError(f"ray (--ray) must be 'auto', 'local', HOST:PORT or ray://HOST:PORT, got {address!r}")
    return address


def run_environment() -> dict:
    """The software, the device and the CPU's arithmetic (:mod:`cnaplib.experiments.hardware`) of
    this process: what a result records under ``environment``."""
    import numpy as np
    import torch

    from .hardware import hardware_identity

    device = current_device()
    env = {
        "python": sys.version.split()[0],
        "torch": torch.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
        "device": device,
    }
    if device == "cuda":
        env["gpu"] = torch.cuda.get_device_name()
    env.update(hardware_identity())  # bit for bit holds only between machines that round alike
    return env


@functools.lru_cache(maxsize=None)
def _worker_fingerprint() -> str:
    """The fingerprint of the library this worker imported, computed once (its code is fixed once imported)."""
    return source_fingerprint()


def execute_run(run: RunSpec, checkpoint: Path | None = None) -> dict:
    """Execute one run where this is called (a worker): its result, wall time, environment, code.

    Only plain data goes back, so a worker needs no access to the driver's results folder; a
    ``checkpoint`` path (:mod:`cnaplib.checkpoints`) is given only where it shares that folder.
    """
    from ..checkpoints import checkpoint_at  # imports torch: not at the top, where --help reads this module

    start = time.perf_counter()
    with checkpoint_at(checkpoint):
        result = get_experiment(run.experiment).execute(run)
    seconds = time.perf_counter() - start
    return {"result": result, "seconds": seconds, "environment": run_environment(), "fingerprint": _worker_fingerprint()}


def _prepare_worker(device: str | None, ignore_interrupt: bool) -> None:
    """Set up a worker process once: its device, one torch thread, freed memory kept."""
    import torch

    from ..memory import keep_freed_memory

    if ignore_interrupt:  # Ctrl-C reaches the whole process group: the parent handles it and ends the workers
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if device is not None:  # a forkserver child has the server's environment, not the parent's
        os.environ[DEVICE_ENV] = device
    # One thread per worker: N workers on N cores, and the thread count a run's numbers can depend on.
    torch.set_num_threads(1)
    keep_freed_memory()


def _ray_task(run: RunSpec) -> dict:
    """What one Ray task runs: a worker set up (once per worker process), then :func:`execute_run`."""
    if not getattr(_ray_task, "prepared", False):
        _prepare_worker(None, ignore_interrupt=False)  # CNAP_DEVICE comes with the runtime environment
        _ray_task.prepared = True
    return execute_run(run)


def _finished(run: RunSpec, out: dict) -> Finished:
    return Finished(run, out["result"], out["seconds"], out["environment"], out["fingerprint"])


class Backend:
    """Executes runs: :meth:`execute` pulls runs and yields each as it finishes. Used as a context
    manager; leaving it on an exception cancels the runs in flight and stops the workers."""

    description = "?"
    """how the runs execute, for people: 'serial', '2 local workers', ..."""
    device = "cpu"
    """the resolved device the runs use"""
    checkpoint_dir: Path | None = None
    """where runs that can checkpoint (:mod:`cnaplib.checkpoints`) write ``<run_id>.ckpt``; set by
    the runner for the backends that execute on this machine (None: no checkpoints)"""
    local = True
    """whether runs execute on this machine, with the results folder at hand"""

    def checkpoint_of(self, run: RunSpec) -> Path | None:
        from ..checkpoints import CHECKPOINT_SUFFIX

        return None if self.checkpoint_dir is None else self.checkpoint_dir / f"{run.run_id}{CHECKPOINT_SUFFIX}"

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)

    def execute(self, runs: Iterable[RunSpec]) -> Iterator[Finished]:
        raise NotImplementedError

    def close(self, failed: bool = False) -> None:
        """Release the workers; with ``failed``, first cancel what is still in flight."""


class Serial(Backend):
    """One run at a time, in this process: the runner's original path (the toy experiments of
    tests, registered in this process only, run here)."""

    description = "serial"

    def __init__(self, device: str):
        self.device = resolve_device(device)

    def execute(self, runs):
        from ..checkpoints import checkpoint_at

        for run in runs:
            start = time.perf_counter()
            with checkpoint_at(self.checkpoint_of(run)):
                result = get_experiment(run.experiment).execute(run)
            yield Finished(run, result, time.perf_counter() - start, run_environment(), None)


class _Windowed(Backend):
    """A backend that keeps up to :attr:`slots` runs in flight on workers elsewhere."""

    slots = 1

    def __init__(self):
        self._inflight: dict = {}  # handle -> run

    def _submit(self, run: RunSpec):
        raise NotImplementedError

    def _wait(self, handles: list) -> list:
        """Block until one or more of ``handles`` have finished; return those."""
        raise NotImplementedError

    def _collect(self, handle) -> dict:
        """The output of :func:`execute_run` for a finished handle (re-raising a worker's error)."""
        raise NotImplementedError

    def _cancel(self, handles: list) -> None:
        raise NotImplementedError

    def execute(self, runs):
        runs = iter(runs)
        exhausted = False
        while True:
            while not exhausted and len(self._inflight) < self.slots:
                run = next(runs, None)  # the runner claims it now, just before it is submitted
                if run is None:
                    exhausted = True
                else:
                    self._inflight[self._submit(run)] = run
            if not self._inflight:
                return
            for handle in self._wait(list(self._inflight)):
                out = self._collect(handle)
                yield _finished(self._inflight.pop(handle), out)

    def close(self, failed=False):
        if failed and self._inflight:
            self._cancel(list(self._inflight))
        self._inflight.clear()


class LocalPool(_Windowed):
    """``jobs`` worker processes on this machine, one run each at a time, one torch thread each."""

    def __init__(self, jobs: int, device: str):
        super().__init__()
        self.slots, self.device = jobs, resolve_device(device)
        self.description = f"{jobs} local worker processes"
        # forkserver: children forked from a clean server (torch imported once there), so they
        # inherit no claim's flock and start fast; spawn where there is no forkserver.
        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        context = multiprocessing.get_context(method)
        if method == "forkserver":
            context.set_forkserver_preload(["torch", "cnaplib.experiments.backends"])  # no effect once the server runs
        self._pool = concurrent.futures.ProcessPoolExecutor(
            jobs, mp_context=context, initializer=_prepare_worker, initargs=(self.device, True))

    def _submit(self, run):
        return self._pool.submit(execute_run, run, self.checkpoint_of(run))

    def _wait(self, handles):
        done, _ = concurrent.futures.wait(handles, return_when=concurrent.futures.FIRST_COMPLETED)
        return [h for h in handles if h in done]  # submission order: deterministic where several finish at once

    def _collect(self, handle):
        return handle.result()

    def _cancel(self, handles):
        for future in handles:
            future.cancel()
        # A running future cannot be cancelled, and its result would be thrown away: end the
        # workers now rather than let them finish runs of hours. (ProcessPoolExecutor has no public
        # way to do it before Python 3.14's terminate_workers.)
        for process in list((getattr(self._pool, "_processes", None) or {}).values()):
            process.terminate()

    def close(self, failed=False):
        super().close(failed)
        self._pool.shutdown(wait=True, cancel_futures=True)


def import_ray():
    """The ``ray`` module, or an ImportError that says how to get it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError("--ray needs Ray: pip install 'ray==2.60.0' (the version requirements.txt pins)") from err
    return ray


def ray_job_environment() -> dict:
    """The runtime environment of a Ray job that runs this library: the ``cnaplib`` package folder,
    shipped to every node (Ray can upload a local folder only for a whole job, at ``ray.init``)."""
    return {"py_modules": [str(LIBRARY_DIR)]}


def start_local_ray(num_cpus: int, attempts: int = 3):
    """Start a light Ray cluster on this machine, with ``num_cpus`` CPUs, and connect to it; return ``ray``.

    No dashboard, a small object store, no worker output copied to this terminal (a failing run
    still raises here, with its traceback); the job ships this library (:func:`ray_job_environment`).
    Ray's raylet gives its metrics agent a fixed 15 s to start and dies otherwise, which a busy
    machine can miss (ray-project/ray#65983): a start-up that times out is tried ``attempts`` times.
    """
    ray = import_ray()
    for attempt in range(1, attempts + 1):
        try:
            ray.init(address=LOCAL_RAY, num_cpus=num_cpus, include_dashboard=False, object_store_memory=RAY_OBJECT_STORE_BYTES,
                     log_to_driver=False, logging_level=logging.WARNING, runtime_env=ray_job_environment())
            return ray
        except Exception as err:
            if "timed out during startup" not in str(err) or attempt == attempts:
                raise
            ray.shutdown()  # whatever half-started; the next attempt starts afresh
            logging.getLogger(__name__).warning("the local Ray cluster timed out starting (a busy machine?); attempt %d of %d",
                                                attempt + 1, attempts)
    raise AssertionError("unreachable")


class RayCluster(_Windowed):
    """One Ray task per run (1 CPU; 1 GPU on cuda) on a Ray cluster; the results come back here.

    ``address``: :data:`LOCAL_RAY` (a cluster started for the call on ``jobs`` CPUs, default all of
    this machine's, and shut down after), ``'auto'`` or an address of a running cluster. The job
    ships this library to the cluster (:func:`ray_job_environment`), so the workers run this
    driver's code, which the runner checks. A process already connected to Ray
    (``ray.is_initialized()``, e.g. by :func:`start_local_ray`) runs on that connection and keeps
    it. At most ``jobs`` runs are in flight (default: one per CPU of the cluster, or per GPU on
    cuda), so claims are taken only as the cluster can start runs.
    """

    local = False  # its runs execute on other machines: no checkpoints

    def __init__(self, address: str, jobs: int | None, device: str):
        super().__init__()
        ray = self._ray = import_ray()
        self._owned = not ray.is_initialized()
        if self._owned:
            if address == LOCAL_RAY:
                start_local_ray(jobs or os.cpu_count() or 1)
            else:
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING, runtime_env=ray_job_environment())
        try:
            resources = ray.cluster_resources()
            self.device = resolve_device(device, gpus=int(resources.get("GPU", 0)))
            gpu = self.device == "cuda"
            self.slots = jobs or max(1, int(resources.get("GPU" if gpu else "CPU", 1)))
            if not self._owned:
                where = "the Ray cluster this process is connected to"
            else:
                where = "a local Ray cluster" if address == LOCAL_RAY else f"the Ray cluster at {address}"
            self.description = f"{where}, {self.slots} runs at a time"
            self._task = ray.remote(_ray_task).options(
                num_cpus=1, num_gpus=1 if gpu else 0,
                runtime_env={"env_vars": {DEVICE_ENV: self.device}},  # per call; the library came with the job
            )
        except BaseException:
            self._shutdown()
            raise

    def _submit(self, run):
        return self._task.remote(run)

    def _wait(self, handles):
        ready, _ = self._ray.wait(handles, num_returns=1)
        return ready

    def _collect(self, handle):
        return self._ray.get(handle)

    def _cancel(self, handles):
        for ref in handles:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # already finished, or its worker gone: nothing left to stop
                pass

    def _shutdown(self):
        if self._owned:
            self._ray.shutdown()  # a local cluster stops; on a remote one, the job's tasks end with it
            self._owned = False

    def close(self, failed=False):
        super().close(failed)
        self._shutdown()


def make_backend(jobs: int | None, ray: str | None, device: str) -> Backend:
    """The backend for ``jobs`` (None: 1; with ``ray``, one per CPU of the cluster), ``ray`` (None:
    none) and ``device`` ('cpu', 'cuda' or 'auto')."""
    check_jobs(jobs)
    check_ray_address(ray)
    if ray is not None:
        return RayCluster(ray, jobs, device)
    if jobs is None or jobs == 1:
        return Serial(device)
    return LocalPool(jobs, device)
