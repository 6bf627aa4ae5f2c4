"""Running the study's independent tasks in parallel: worker processes (default) or a Ray cluster.

Every unit of work the study hands out (a teaching session, a batch of robot
trials, a cross-validation fold) is a picklable callable applied to a
self-contained item whose seeds derive from its identity, so the results do
not depend on the backend, the number of workers or the order tasks finish in.
:func:`map_tasks` returns the results in input order with a rich progress bar.  It also brings
back what each task fitted (:mod:`keylfd.tally`: the counts of the study's phase profile) and the
goal-ridge choices it made, and hands every task the choices its caller knows
(:func:`keylfd.ridge.known_choices`, content-keyed), so a later phase does not repeat the ridge
search of a training set an earlier one already searched.

Backends
--------
:class:`ProcessBackend`
    A :class:`concurrent.futures.ProcessPoolExecutor` whose workers never
    inherit the caller's memory: a parent that has rendered holds an EGL
    context that a forked child must not inherit.  Workers fork from a
    *forkserver* (a fresh interpreter that preloads the study modules and
    never renders; *spawn* where there is none), so after the first pool a
    new one starts in ~0.1 s instead of re-importing everything (several
    seconds per pool with spawn).  ``MUJOCO_GL`` defaults to ``egl`` before
    the server starts.  ``jobs == 1`` (or a single task) runs in-process.
:class:`RayBackend`
    ``address="auto"``: the cluster named by the ``RAY_ADDRESS`` environment
    variable if it is set, else a private local Ray instance started for this
    run, every server bound to 127.0.0.1, no dashboard, stopped by
    :meth:`RayBackend.close`.  Any other ``address`` (``host:port`` of a GCS
    started with ``ray start --head``, or ``ray://host:port``) connects to
    that running cluster (a loopback host keeps this driver on loopback).  Its nodes need keylfd installed,
    and the study's
    output directory must be on a filesystem they share (the teaching
    sessions write their SQLite stores there).  Workers get ``MUJOCO_GL``
    (``egl`` unless the caller set another) through the job's runtime_env.
    Their output is not forwarded (it would tear the progress bars); a task's
    exception is re-raised in the caller, a :class:`KeylfdError` as itself.
"""

from __future__ import annotations

import functools
import ipaddress
import multiprocessing
import os
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any, Protocol

from keylfd.errors import BackendError, DataError, KeylfdError
from keylfd import tally

#: Object store of a private local instance: the study passes kilobytes to megabytes per task.
LOCAL_OBJECT_STORE_BYTES = 512 * 2**20
#: Seconds to wait for a cluster's port before giving up (ray.init itself retries for minutes).
CONNECT_TIMEOUT = 5.0
_MISSING = "--ray needs the optional extra: pip install 'keylfd[ray]'"
#: Imported once by the forkserver, so that its workers start with them loaded.
PRELOAD: tuple[str, ...] = ("keylfd.study.run",)


def quiet_worker() -> None:
    """Set up a study worker: headless rendering, and no RuntimeWarning noise.

    Perception averages empty slices for fully hidden patches; the outcome is handled, the noise is not
    useful.
    """
    warnings.simplefilter("ignore", RuntimeWarning)
    os.environ.setdefault("MUJOCO_GL", "egl")


class Backend(Protocol):
    """Where :func:`map_tasks` runs its tasks."""

    name: str

    def workers(self, jobs: int | None) -> int:
        """Tasks in flight at once for a requested ``jobs`` (None = what the backend has)."""

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
            done: Callable[[], None]) -> list[Any]:
        """``[fn(x) for x in items]`` in input order; ``done()`` once per finished task."""

    def close(self) -> None:
        """Release what the backend started."""


def _check_jobs(jobs: int) -> int:
    if int(jobs) < 1:
        raise DataError(f"jobs: expected an integer >= 1, got {jobs}")
    return int(jobs)


def _context() -> multiprocessing.context.BaseContext:
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    # The server imports mujoco at preload: its GL backend must be chosen before.
    os.environ.setdefault("MUJOCO_GL", "egl")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))  # no effect once the server runs
    return ctx


class ProcessBackend:
    """Worker processes on this machine, forked from a clean forkserver (see the module docstring)."""

    name = "processes"

    def workers(self, jobs: int | None) -> int:
        return _check_jobs((os.cpu_count() or 1) if jobs is None else jobs)

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
            done: Callable[[], None]) -> list[Any]:
        out: list[Any] = [None] * len(items)
        if workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                out[i] = fn(item)
                done()
            return out
        with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=_context()) as pool:
            futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
            pending = set(futures)
            try:
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in finished:
                        out[futures[f]] = f.result()
                        done()
            except BaseException:
                for f in pending:
                    f.cancel()
                raise
        return out

    def close(self) -> None:
        return None


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    return fn(item)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError(_MISSING) from None
    return ray


def _host_port(address: str) -> tuple[str, int]:
    """``host:port`` (optionally ``ray://``-prefixed) -> (host, port); BackendError otherwise."""
    rest = address.removeprefix("ray://")
    host, sep, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BackendError(f"--ray: got {address!r}, expected 'auto', 'HOST:PORT' or 'ray://HOST:PORT'")
    return host, int(port)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _reachable(address: str) -> None:
    host, port = _host_port(address)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as err:
        raise BackendError(f"--ray {address}: no Ray cluster reachable at {host}:{port} ({err})") from None


def _loopback_only() -> None:
    # On Linux Ray resolves a node IP of 127.0.0.1 to the machine's outward address and binds
    # its servers there; this switch (read by ray_constants at import) keeps them on loopback.
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    constants = sys.modules.get("ray._private.ray_constants")
    if constants is not None:
        constants.ENABLE_RAY_CLUSTER = False


class RayBackend:
    """Tasks as Ray remote functions (one CPU each) on a local instance or a running cluster.

    Parameters
    ----------
    address : str
        ``"auto"`` or a cluster address, see the module docstring.  Connects
        (or starts) on construction; if this process is already connected to
        Ray, that connection is used and left open by :meth:`close`.
    num_cpus : int or None
        CPUs of a private local instance (default: all of this machine's).
    """

    name = "ray"

    def __init__(self, address: str = "auto", num_cpus: int | None = None):
        self.address = str(address)
        self.num_cpus = num_cpus
        env_address = os.environ.get("RAY_ADDRESS", "")
        target = env_address if self.address == "auto" and env_address else self.address
        # A loopback address is a cluster on this machine: the driver must stay on loopback too,
        # or Ray rewrites the address to the outward IP, where nothing listens.
        if target == "auto" or _is_loopback(_host_port(target)[0]):
            _loopback_only()
        ray = _import_ray()
        if target != "auto":
            _reachable(target)  # ray.init would retry an unreachable address for minutes
        self._ray = ray
        self._owned = not ray.is_initialized()
        if not self._owned:
            return
        runtime_env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}
        common = dict(runtime_env=runtime_env, log_to_driver=False, logging_level="WARNING")
        try:
            if target == "auto":
                ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                         object_store_memory=LOCAL_OBJECT_STORE_BYTES, **common)
            else:
                ray.init(address=target, **common)
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, ValueError, ...
            where = "cannot start a local Ray instance" if target == "auto" else f"cannot connect to {target}"
            raise BackendError(f"--ray {self.address}: {where}: {err}") from None

    def workers(self, jobs: int | None) -> int:
        if jobs is not None:
            return _check_jobs(jobs)
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
            done: Callable[[], None]) -> list[Any]:
        ray = self._ray
        # ray.remote takes plain functions only: a trampoline runs any picklable callable, stored once.
        remote = ray.remote(num_cpus=1)(_call)
        fn_ref = ray.put(fn)
        out: list[Any] = [None] * len(items)
        index: dict[Any, int] = {}
        queue = iter(enumerate(items))
        pending: list[Any] = []

        def submit(n: int) -> None:
            for i, item in queue:
                ref = remote.remote(fn_ref, item)
                index[ref] = i
                pending.append(ref)
                if len(pending) >= n:
                    return

        # At most ``workers`` tasks in flight, so --jobs bounds the load on a shared cluster too.
        submit(workers)
        try:
            while pending:
                finished, rest = ray.wait(pending, num_returns=1)
                pending[:] = rest
                for ref in finished:
                    out[index[ref]] = ray.get(ref)
                    done()
                submit(workers)
        except BaseException as err:
            for ref in pending:
                ray.cancel(ref)
            cause = getattr(err, "cause", None)
            # A user error inside a task reads the same as on the process backend.
            if isinstance(err, ray.exceptions.RayTaskError) and isinstance(cause, KeylfdError):
                raise cause from None
            raise
        return out

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False


def backend_for(ray: str | None, num_cpus: int | None = None) -> Backend:
    """The backend of ``--ray`` (None: worker processes)."""
    return ProcessBackend() if ray is None else RayBackend(ray, num_cpus=num_cpus)


@contextmanager
def open_backend(ray: str | None, num_cpus: int | None = None) -> Iterator[Backend]:
    """:func:`backend_for`, closed (Ray shut down if this started it) on exit."""
    backend = backend_for(ray, num_cpus)
    try:
        yield backend
    finally:
        backend.close()


def _progress(enabled: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    disable=not enabled)


def map_tasks(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int | None = None, label: str = "",
              progress: bool = False, backend: Backend | None = None) -> list[Any]:
    """``[fn(x) for x in items]`` run on ``backend`` (default worker processes), in input order.

    Parameters
    ----------
    fn : callable
        A module-level function (or a :func:`functools.partial` of one): it is pickled by reference.
    items : sequence
        Picklable, self-contained task inputs.
    jobs : int or None
        Tasks in flight at once (None: all cores, or all of the Ray cluster's CPUs).
    label : str
        Progress bar description.
    progress : bool
        Show a rich progress bar.
    backend : Backend or None
        :class:`ProcessBackend` (default) or :class:`RayBackend`.
    """
    backend = backend or ProcessBackend()
    items = list(items)
    workers = backend.workers(jobs)
    with _progress(progress) as bar:
        task = bar.add_task(label, total=len(items))
        traced = functools.partial(_tallied, fn, _known_choices())
        triples = backend.run(traced, items, workers, lambda: bar.advance(task))
    for _, counted, choices in triples:  # what each task fitted and chose, wherever it ran, kept here
        tally.merge(counted)
        if choices:
            _ridge().remember_choices(choices)
    return [result for result, _, _ in triples]


def _ridge() -> Any:
    import keylfd.ridge

    return keylfd.ridge


def _known_choices() -> dict[str, Any]:
    """This process's goal-ridge choices; none if it never loaded the ridge search (nor the HMM code)."""
    return _ridge().known_choices() if "keylfd.ridge" in sys.modules else {}


def _tallied(fn: Callable[[Any], Any], known: dict[str, Any], item: Any) -> tuple[Any, tally.Tally, dict]:
    """``fn(item)``, the HMM fits it ran (:mod:`keylfd.tally`) and the goal ridges it chose.

    ``known`` are the ridge choices the caller's process has made (content-keyed, so a task that
    meets the same training set again reuses the choice instead of repeating the search); the
    choices this task adds go back with its result.  The task runs inside
    :func:`keylfd.tally.remembering`: its selections may reuse those its worker already made.
    A task that never fits a model does not load the HMM code for this.
    """
    if known:
        _ridge().remember_choices(known)
    before = set(_known_choices())
    wall, cpu = time.perf_counter(), time.process_time()
    with tally.isolated() as counted, tally.remembering():
        result = fn(item)
    # the tasks' own time, summed over workers: the work a phase did, whatever the machine's load
    counted.seconds["task_wall"] = time.perf_counter() - wall
    counted.seconds["task_cpu"] = time.process_time() - cpu
    added = {k: v for k, v in _known_choices().items() if k not in before}
    return result, counted, added
