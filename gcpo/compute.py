"""Where a stage's work runs: processes on this machine (``local``) or tasks on a Ray cluster (``ray``).

Two shapes of work fan out of a stage, and both go through this module:

- :func:`run_jobs`: ``fn(**job)`` for every job, results in job order (the seeds / variants of
  the learning stages and of the evaluations: :func:`gcpo.pipeline.common.run_replicates`);
- :func:`map_chunks`: ``fn(task)`` for every task in a process whose worker state was built by
  ``initializer(*initargs)``, each result handed to ``on_result`` as it arrives, in completion
  order (the grid rollouts in chunks and the mirror replays:
  :func:`gcpo.demos.collect.run_in_workers`).

Which backend runs them is the ``compute`` section of the params file
(:class:`gcpo.config.ComputeParams`; any object with its ``backend``, ``address`` and
``cpus_per_task`` attributes), passed down explicitly from each stage script; ``None`` is
``local``. The backend decides where and how fast, never what: every job and every chunk
computes the same bytes on either.

``local`` (what the stages always did): :func:`run_jobs` runs a single job in this process and
several in ``spawn`` processes, one fresh (non-daemon) process per job, at most one per
core; :func:`map_chunks` runs the tasks in this process for one worker and in a pool of
``n_workers`` processes (``fork`` where there is one) otherwise, each worker built once by the
initializer.

``ray``: :func:`start` connects this process to Ray once (``ray.init``; ``address`` None starts
a Ray instance for the stage, ``"auto"`` joins the cluster running on this machine,
``"host:6379"`` / ``"ray://host:10001"`` a given one). Every job and every chunk is one Ray task
reserving ``cpus_per_task`` CPUs, retried up to :data:`MAX_RETRIES` times when its worker
process or node dies (a chunk is idempotent: it always flies the same goals from the same
seeds, and writes its resume file atomically). A job runs in a fresh worker process, as
locally (``max_calls=1``); a chunk worker keeps the state its initializer built, keyed by the
initializer's arguments (the env kwargs and the controller spec), so a reused worker builds its
env and controller once. The workers get what makes them compute as a local process does
(:func:`worker_env`): the CPU-ISA pins of :mod:`gcpo.determinism` (they must be in the
environment before torch loads), the thread counts set here, and this process's ``PYTHONPATH``
with the folder of this ``gcpo`` first, so that they import the same code; each task runs in
this process's working directory, so relative paths mean what they mean here. On a cluster of
several machines that directory must be the same path on every node (a shared filesystem): the
tasks read their inputs and write their outputs there. Results come back pickled, exactly as a
``multiprocessing`` pool returns them.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import pickle
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Protocol, Sequence

from gcpo.determinism import PINNED_ISA
from gcpo.files import one_line

__all__ = [
    "BACKENDS", "MAX_RETRIES", "RAY_MISSING", "ComputeError", "ComputeSpec", "init_options", "map_chunks", "run_jobs",
    "start", "worker_env",
]  # fmt: skip

BACKENDS: tuple[str, ...] = ("local", "ray")
"""the values of ``compute.backend``"""
MAX_RETRIES = 3
"""how often Ray re-runs a task whose worker process or node died"""
RAY_MISSING = "compute.backend = 'ray' needs Ray: pip install -e .[ray]"
"""the error when the ray backend is asked for and Ray is not installed"""
THREAD_VARS: tuple[str, ...] = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""thread counts a Ray worker inherits from this process when they are set here"""
CONNECT_TIMEOUT_S = 10.0
"""how long :func:`start` waits for a given cluster address to answer"""


class ComputeError(RuntimeError):
    """The compute backend cannot run: Ray is not installed, or its cluster does not answer
    (stages print it as one line, exit status 2)."""


class ComputeSpec(Protocol):
    """What this module reads of a ``compute`` section (:class:`gcpo.config.ComputeParams`)."""

    backend: str
    address: str | None
    cpus_per_task: int


def _backend(compute: ComputeSpec | None) -> str:
    backend = "local" if compute is None else compute.backend
    if backend not in BACKENDS:
        raise ValueError(f"compute.backend = {backend!r}; allowed: one of {', '.join(map(repr, BACKENDS))}")
    return backend


# ---------------------------------------------------------------------------- Ray session
def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ComputeError(RAY_MISSING) from None
    return ray


def worker_env(environ: Any = None) -> dict[str, str]:
    """The environment variables every Ray worker of this process gets (its ``runtime_env``):
    the CPU-ISA pins (:data:`gcpo.determinism.PINNED_ISA`, and ``GCPO_NATIVE_ISA``) and the
    thread counts (:data:`THREAD_VARS`) that are set here, and ``PYTHONPATH``: the folder of
    this ``gcpo`` package first, then this process's ``PYTHONPATH``."""
    environ = os.environ if environ is None else environ
    env = {k: environ[k] for k in (*PINNED_ISA, "GCPO_NATIVE_ISA", *THREAD_VARS) if k in environ}
    root = str(Path(__file__).resolve().parents[1])
    paths = [root] + [p for p in environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != root]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def _probe(address: str) -> None:
    """A given ``host:port`` (or ``ray://host:port``) must accept a connection: Ray itself would
    wait minutes for a cluster that is not there."""
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, _, port = hostport.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError) as e:
        why = getattr(e, "strerror", None) or one_line(e) or type(e).__name__
        raise ComputeError(
            f"compute.address = {address!r}: no Ray cluster answers at {host}:{port} ({why}); "
            f"start one (ray start --head) or fix the address"
        ) from None


def init_options(address: str | None) -> dict[str, Any]:
    """The keyword arguments of :func:`start`'s ``ray.init`` for ``compute.address``: the
    workers' environment (:func:`worker_env`) as the job's ``runtime_env``; for None, a new Ray
    instance without a dashboard whose workers run at this process's priority (Ray's default
    niceness of 15 would let any other work on the machine slow them, as it does not slow the
    processes of a local pool)."""
    options: dict[str, Any] = {"runtime_env": {"env_vars": worker_env()}, "logging_level": logging.WARNING}
    if address is None:
        options.update(address="local", include_dashboard=False, _system_config={"worker_niceness": 0})
    else:
        options.update(address=address)
    return options


def start(compute: ComputeSpec | None) -> None:
    """Make this process ready to run ``compute``'s work: nothing for ``local``; for ``ray``,
    ``ray.init`` once per process (a later call, or a Ray already initialised here, reuses the
    connection). A missing Ray or a cluster that does not answer is a :class:`ComputeError`."""
    if _backend(compute) == "ray":
        _ray_session(compute)


_SESSION: dict[str, Any] = {}
"""``address``: what :func:`start` last initialised Ray with in this process"""


def _ray_session(compute: ComputeSpec) -> Any:
    ray = _import_ray()
    address = compute.address
    if ray.is_initialized():
        if _SESSION.get("address", address) == address:  # this cluster, or a Ray the caller initialised
            return ray
        ray.shutdown()  # ours, for another cluster
    if address not in (None, "auto"):
        _probe(address)
    try:
        ray.init(**init_options(address))
    except Exception as e:  # ConnectionError, RuntimeError, ...: one line naming the address
        where = "a Ray instance for this stage cannot start" if address is None else "cannot join the Ray cluster"
        raise ComputeError(f"compute.address = {address!r}: {where} ({type(e).__name__}: {one_line(e)})") from None
    _SESSION["address"] = address
    return ray


_REMOTES: dict[tuple, Any] = {}


def _remote(ray: Any, fn: Callable[..., Any], cpus: int, **options: Any) -> Any:
    key = (fn.__name__, cpus, tuple(sorted(options.items())))
    if key not in _REMOTES:
        _REMOTES[key] = ray.remote(num_cpus=cpus, max_retries=MAX_RETRIES, **options)(fn)
    return _REMOTES[key]


@contextlib.contextmanager
def _in_dir(cwd: str) -> Iterator[None]:
    """Run in ``cwd`` (the stage's working directory), as a local worker would."""
    here = os.getcwd()
    try:
        os.chdir(cwd)
    except OSError as e:
        raise ComputeError(
            f"the stage's folder {cwd} is not here on {socket.gethostname()} ({e.strerror}): every node of the "
            f"Ray cluster must see it at the same path"
        ) from None
    try:
        yield
    finally:
        os.chdir(here)


def _wait_all(ray: Any, refs: Sequence[Any], on_done: Callable[[int, Any], None]) -> None:
    """``on_done(i, value)`` for each of ``refs`` as it completes; the first failure cancels the
    rest and is raised: a task's own exception as it raised it (Ray's error, with the remote
    traceback, chained as its cause), a dead worker after its retries as Ray's error."""
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # the task's own exception, as a local run raises it
                    cause = getattr(e, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from e
                    raise
                on_done(index[ref], value)
    except BaseException:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref)
        raise


# ---------------------------------------------------------------------------- jobs
def _call(fn: Callable[..., Any], job: dict[str, Any]) -> Any:
    import torch

    torch.set_num_threads(1)
    return fn(**job)


def _ray_job(fn: Callable[..., Any], job: dict[str, Any], cwd: str) -> bytes:
    with _in_dir(cwd):
        return pickle.dumps(_call(fn, job), protocol=pickle.HIGHEST_PROTOCOL)


def run_jobs(
    fn: Callable[..., Any], jobs: Sequence[dict[str, Any]], n_workers: int | None = None,
    compute: ComputeSpec | None = None,
) -> list[Any]:
    """``fn(**job)`` for every job; the results in job order.

    ``local``: one job runs in this process; several run in parallel ``spawn`` processes, a
    fresh one per job (not a daemon: a job may start its own env workers), at most ``n_workers``
    (default: one per core) at once. ``ray``: one task
    per job (a fresh worker process each, ``cpus_per_task`` CPUs), as many at once as the
    cluster has room for; ``n_workers`` is not used.
    """
    if _backend(compute) == "ray":
        ray = _ray_session(compute)
        task = _remote(ray, _ray_job, compute.cpus_per_task, max_calls=1)
        cwd = os.getcwd()
        refs = [task.remote(fn, job, cwd) for job in jobs]
        results: dict[int, Any] = {}
        _wait_all(ray, refs, lambda i, blob: results.__setitem__(i, pickle.loads(blob)))
        return [results[i] for i in range(len(jobs))]
    n = min(len(jobs), n_workers or os.cpu_count() or 1)
    if n <= 1:
        return [fn(**job) for job in jobs]
    return _local_jobs(fn, jobs, n)


PR_SET_PDEATHSIG = 1
"""``prctl`` option (linux/prctl.h): the signal this process gets when its parent ends"""


def die_with_parent(parent_pid: int) -> None:
    """End this process when the process ``parent_pid`` that started it ends, however it ends: a
    stage killed by SIGTERM or SIGKILL skips the clean-up that terminates its job processes, which
    would otherwise train on to the end with no one to take their results. On Linux the kernel
    sends this process SIGTERM (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread checks the
    parent every second and exits."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0:
                if os.getppid() != parent_pid:  # it ended before the call
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="gcpo-parent-watch", daemon=True).start()


def _job_process(conn: Any, fn: Callable[..., Any], job: dict[str, Any], parent_pid: int) -> None:
    """A local job's process: its result (or its exception) back through ``conn``; it ends with
    the process that started it (:func:`die_with_parent`)."""
    die_with_parent(parent_pid)
    try:
        out = ("ok", _call(fn, job))
    except BaseException as e:  # re-raised in the parent, as a pool does
        out = ("error", e)
    try:
        conn.send(out)
    except Exception as e:  # an unpicklable result or exception
        conn.send(("error", RuntimeError(f"{type(e).__name__}: {one_line(e)}")))
    conn.close()


def _local_jobs(fn: Callable[..., Any], jobs: Sequence[dict[str, Any]], n: int) -> list[Any]:
    """Every job in a fresh ``spawn`` process, ``n`` at a time, the results in job order. The
    processes are not daemons (a pool's are), so a job may start processes of its own: a
    training's env workers (:class:`gcpo.rl.workers.WorkerVecEnv`)."""
    ctx = mp.get_context("spawn")
    results: dict[int, Any] = {}
    running: dict[int, tuple[Any, Any]] = {}
    todo = list(range(len(jobs)))
    try:
        while todo or running:
            while todo and len(running) < n:
                i = todo.pop(0)
                parent, child = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_job_process, args=(child, fn, jobs[i], os.getpid()))
                proc.start()
                child.close()
                running[i] = (proc, parent)
            ready = mp.connection.wait([conn for _, conn in running.values()])
            for i in [i for i, (_, conn) in running.items() if conn in ready]:
                proc, conn = running.pop(i)
                try:
                    status, value = conn.recv()
                except EOFError:  # it died before it could answer
                    status, value = "died", None
                proc.join()
                conn.close()
                if status == "died":
                    raise RuntimeError(f"job {i} died (exit code {proc.exitcode})")
                if status != "ok":
                    raise value
                results[i] = value
    finally:
        for proc, conn in running.values():
            proc.terminate()
            proc.join()
            conn.close()
    return [results[i] for i in range(len(jobs))]


# ---------------------------------------------------------------------------- chunks
_STATE: list[Any] = [None]
"""the key of the worker state a Ray worker process holds (see :func:`_ray_chunk`)"""


def _ray_chunk(
    fn: Callable[[Any], Any], task: Any, initializer: Callable[..., None], initargs: tuple, cwd: str
) -> tuple[int, bytes]:
    """One chunk in a Ray worker: the worker state is built by ``initializer(*initargs)`` the
    first time this process sees those arguments (in this folder), and kept for the next."""
    with _in_dir(cwd):
        key = (cwd, initializer.__module__, initializer.__qualname__, pickle.dumps(initargs))
        if _STATE[0] != key:
            _STATE[0] = None
            initializer(*initargs)
            _STATE[0] = key
        return os.getpid(), pickle.dumps(fn(task), protocol=pickle.HIGHEST_PROTOCOL)


def map_chunks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    on_result: Callable[[Any], None],
    *,
    n_workers: int,
    initializer: Callable[..., None],
    initargs: tuple = (),
    cleanup: Callable[[], None] | None = None,
    method: str | None = None,
    compute: ComputeSpec | None = None,
) -> int:
    """``fn(task)`` for every task, each call in a process whose state ``initializer(*initargs)``
    built; ``on_result`` gets each result here, as it arrives (in completion order). Returns the
    number of processes that ran tasks.

    ``local``: ``n_workers`` (>= 1) is capped at the number of tasks; one runs the tasks in this
    process (built once, ``cleanup()`` after), more run in a pool of that many processes started
    with ``method`` (default ``fork`` where there is one, else ``spawn``). ``ray``: one task per
    chunk, as many at once as the cluster has room for (``n_workers`` and ``method`` are not
    used); a worker builds its state once per distinct ``initargs``.
    """
    if _backend(compute) == "ray":
        if not tasks:
            return 1
        ray = _ray_session(compute)
        remote = _remote(ray, _ray_chunk, compute.cpus_per_task)
        cwd = os.getcwd()
        refs = [remote.remote(fn, task, initializer, tuple(initargs), cwd) for task in tasks]
        pids: set[int] = set()

        def done(_: int, value: tuple[int, bytes]) -> None:
            pids.add(value[0])
            on_result(pickle.loads(value[1]))

        _wait_all(ray, refs, done)
        return len(pids)
    workers = min(n_workers, len(tasks))
    if workers <= 1:
        if tasks:
            initializer(*initargs)
        try:
            for task in tasks:
                on_result(fn(task))
        finally:
            if cleanup is not None:
                cleanup()
        return 1
    method = method or "fork"
    if method not in mp.get_all_start_methods():
        method = "spawn"
    pool = mp.get_context(method).Pool(workers, initializer=initializer, initargs=tuple(initargs))
    try:
        for result in pool.imap_unordered(fn, tasks, chunksize=1):
            on_result(result)
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()
    return workers
