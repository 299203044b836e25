"""Independent jobs of one run on the machine's cores (floor 1, beside ``io``).

:func:`pool` yields a :class:`Pool` whose :meth:`Pool.submit` runs a function in one of at most
:func:`cores` worker processes (``concurrent.futures.ProcessPoolExecutor`` with the ``spawn``
start method, so it behaves alike on every platform and never forks a process holding locks or
threads) and returns a :class:`concurrent.futures.Future`. The functions and their results travel
by ``cloudpickle`` (results of the trajectory laws hold closures). Every worker uses one BLAS thread,
like the caller of ``servelib reproduce``: a result does not depend on the process that computed it.

With one core, inside a daemonic process (a worker of another pool or of a Dask cluster) or with
``workers=1``, the pool runs each job in the calling process when its result is first asked for:
the same results, no processes. Nothing here computes physics.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
import pickle
import signal
from concurrent.futures import Future, ProcessPoolExecutor

import cloudpickle

from servelib.errors import InputError


def cores() -> int:
    """The number of cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity on this platform
        return max(1, os.cpu_count() or 1)


def _init_worker(preload: tuple) -> None:
    """Worker start: one BLAS thread for the worker's life, Ctrl-C left to the parent (which
    stops the pool), matplotlib's non-interactive backend, and the modules ``preload`` imported
    once, before the first job."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in preload:
        importlib.import_module(name)


def _call(payload: bytes) -> bytes:
    fn, args, kwargs = pickle.loads(payload)
    return cloudpickle.dumps(fn(*args, **kwargs))


class _Unpickled(Future):
    """A future holding the unpickled result of a worker's future."""

    def __init__(self, inner: Future):
        super().__init__()
        inner.add_done_callback(self._copy)

    def _copy(self, inner: Future) -> None:
        if inner.cancelled():  # the pool was shut down before the job started
            self.cancel()
            return
        exc = inner.exception()
        if exc is not None:
            self.set_exception(exc)
            return
        try:
            self.set_result(pickle.loads(inner.result()))
        except BaseException as e:  # noqa: BLE001 - handed to whoever waits for the result
            self.set_exception(e)


class _Deferred(Future):
    """A job of the in-process pool: run, in the calling process, when its result is first asked
    for (so that a caller's stage timings and progress lines stay where the work happens)."""

    def __init__(self, fn, args, kwargs):
        super().__init__()
        self._job = (fn, args, kwargs)

    def _run(self) -> None:
        if self._job is None:
            return
        fn, args, kwargs = self._job
        self._job = None
        try:
            self.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - re-raised by result(), as from a worker
            self.set_exception(exc)

    def result(self, timeout=None):
        self._run()
        return super().result(timeout)

    def exception(self, timeout=None):
        self._run()
        return super().exception(timeout)


class Pool:
    """Jobs of one run (module docstring). ``executor`` None: each job runs in the calling process
    when its result is first asked for."""

    def __init__(self, executor: ProcessPoolExecutor | None = None, workers: int = 1):
        self._executor, self.workers = executor, workers

    @property
    def parallel(self) -> bool:
        """Whether jobs run in worker processes."""
        return self._executor is not None

    def submit(self, fn, *args, **kwargs) -> Future:
        """Run ``fn(*args, **kwargs)``; a future of its result (or of its exception)."""
        if self._executor is None:
            return _Deferred(fn, args, kwargs)
        return _Unpickled(self._executor.submit(_call, cloudpickle.dumps((fn, args, kwargs))))


#: The pool that runs every job in the calling process.
INLINE = Pool()


@contextlib.contextmanager
def pool(workers: int | None = None, preload: tuple = ()):
    """A :class:`Pool` of ``workers`` processes (default :func:`cores`), for the ``with`` block.

    The workers start at once, each importing the modules named in ``preload`` while the caller
    goes on. On leaving
    the block, every job still queued is cancelled if the block raised, and the workers are
    joined. ``workers`` below 1 is an :class:`InputError`."""
    n = cores() if workers is None else int(workers)
    if n < 1:
        raise InputError(f"workers must be >= 1, got {workers!r}")
    if n == 1 or multiprocessing.current_process().daemon:
        yield INLINE
        return
    ex = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_init_worker, initargs=(tuple(preload),))
    ok = False
    try:
        for _ in range(n):  # start every worker now, not at the first jobs
            ex.submit(int)
        yield Pool(ex, n)
        ok = True
    finally:
        ex.shutdown(wait=True, cancel_futures=not ok)
