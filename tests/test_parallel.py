"""Jobs in worker processes (servelib.parallel): the same results as in this process, errors
carried back with their type, and a pipeline run whose law comparisons and replays are jobs."""

import json
import math

import numpy as np
import pytest

from servelib import parallel, pipeline
from servelib.errors import InputError
from servelib.laws import LAWS


def _solve(n):
    a = np.vander(np.linspace(1.0, 2.0, n)) + n * np.eye(n)
    return np.linalg.solve(a, np.arange(n, dtype=float))


def _fail(x):
    raise InputError(f"x must be positive, got {x}")


@pytest.fixture(scope="module")
def jobs():
    with parallel.pool(2, preload=("servelib.pipeline",)) as p:
        yield p


def test_pool_results_equal_the_ones_computed_here(jobs):
    assert jobs.parallel and jobs.workers == 2
    futures = [jobs.submit(_solve, n) for n in (3, 8, 20)]
    for n, f in zip((3, 8, 20), futures):
        assert np.array_equal(f.result(timeout=120), _solve(n))
    assert jobs.submit(math.fsum, [0.1] * 10).result(timeout=120) == 1.0   # a built-in by reference


def test_a_job_error_comes_back_with_its_type_and_message(jobs):
    with pytest.raises(InputError, match="x must be positive, got -1"):
        jobs.submit(_fail, -1).result(timeout=120)


def test_the_in_process_pool_runs_a_job_when_its_result_is_asked_for():
    calls = []
    f = parallel.INLINE.submit(calls.append, 1)
    assert calls == [] and not parallel.INLINE.parallel
    assert f.result() is None and calls == [1]
    assert f.result() is None and calls == [1]   # once
    with pytest.raises(InputError, match="got 2"):
        parallel.INLINE.submit(_fail, 2).result()


def test_one_worker_and_bad_counts():
    with parallel.pool(1) as p:
        assert p is parallel.INLINE
    with pytest.raises(InputError, match="workers must be >= 1"):
        with parallel.pool(0):
            pass
    assert parallel.cores() >= 1


def test_a_run_with_jobs_equals_the_run_in_this_process(jobs):
    """The law comparisons and the replay computed by the worker processes give results.json
    (every number and series of the serve and of each law) equal, byte for byte, to the same run
    in this process, and the replay the same path."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        here = pipeline.run("paper", ("kick",), compare=tuple(LAWS), replay=True)
        there = pipeline.run("paper", ("kick",), compare=tuple(LAWS), replay=True, pool=jobs)
    assert json.dumps(pipeline.results_dict(here), sort_keys=True) == \
        json.dumps(pipeline.results_dict(there), sort_keys=True)
    a, b = here.serves["kick"].replay, there.serves["kick"].replay
    assert np.array_equal(a.q, b.q) and np.array_equal(a.t, b.t)
    assert set(there.serves["kick"].laws) == set(LAWS)
