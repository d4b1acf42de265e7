"""Executors of the (slice, district) tasks: same results, same order, whatever runs them."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from corral import ScenarioError, scenario_from_dict
from corral.cspace import build_cspace
from corral.cspace.parallel import (
    AutoExecutor,
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    _chunks,
    make_executor,
)

from .conftest import small_dict


def _square_plus(shared, item):
    """A deterministic task whose result depends on both the shared data and the item."""
    return (item, item * item + shared["offset"])


def assert_same_cells(a, b):
    assert len(a.cells) == len(b.cells)
    for x, y in zip(a.cells, b.cells, strict=True):
        assert (x.index, x.slice, x.district) == (y.index, y.slice, y.district)
        for u, v in [(x.A, y.A), (x.b, y.b), (x.vertices, y.vertices), (x.center, y.center)]:
            assert np.array_equal(u, v)
        assert x.radius == y.radius


@given(st.integers(0, 300), st.integers(1, 40))
def test_chunks_partition_the_items_into_runs(n, chunks):
    parts = _chunks(n, chunks)
    assert [i for p in parts for i in p] == list(range(n))  # in order, each item once
    assert len(parts) == max(1, min(n, chunks))
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1 and (n == 0 or min(sizes) >= 1)


@pytest.mark.parametrize("executor", [
    SerialExecutor(), ProcessExecutor(2), ProcessExecutor(3, chunks_per_worker=1),
    AutoExecutor(workers=2, probe_seconds=0.0, min_parallel_seconds=0.0),  # forced to a pool
    AutoExecutor(workers=2, probe_seconds=0.0, min_parallel_seconds=1e9),  # stays serial
], ids=lambda e: e.description)
def test_executors_keep_item_order_and_report_progress(executor):
    items = list(range(37))[::-1]
    seen = []
    out = executor.map(_square_plus, {"offset": 5}, items,
                       progress=lambda d, t: seen.append((d, t)))
    assert out == [(i, i * i + 5) for i in items]
    assert seen[-1] == (37, 37)
    assert all(t == 37 for _, t in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def _slow_pid(shared, item):
    """The item and the process that ran it, after a pause (so that every process gets some)."""
    import os
    import time

    time.sleep(shared)
    return item, os.getpid()


@pytest.mark.parametrize("workers", [2, 3])
def test_the_calling_process_is_one_of_the_workers(workers):
    """``ProcessExecutor(n)`` is n processes in all: this one runs chunks too (the last ones)
    and the pool's n - 1 the first ones; the results stay in item order."""
    import os

    items = list(range(24))
    out = ProcessExecutor(workers, chunks_per_worker=4).map(_slow_pid, 0.02, items)
    assert [i for i, _ in out] == items
    pids = [p for _, p in out]
    assert os.getpid() in pids and pids[-1] == os.getpid()  # the last chunk: this process
    assert pids[0] != os.getpid()  # the first chunk: the pool
    assert 2 <= len(set(pids)) <= workers  # this one, the pool, and no more than n in all


def test_executor_errors_propagate():
    with pytest.raises(TypeError):
        ProcessExecutor(2).map(_square_plus, {"offset": "x"}, [1, 2, 3])


@pytest.mark.parametrize("bad", [0, -2, "two", "1.5", None])
def test_bad_worker_counts_are_scenario_errors(bad):
    with pytest.raises(ScenarioError, match="--workers"):
        make_executor(bad)


def test_make_executor_choices():
    assert isinstance(make_executor(1), SerialExecutor)
    assert isinstance(make_executor("3"), ProcessExecutor)
    assert isinstance(make_executor("auto"), AutoExecutor)
    assert isinstance(make_executor(4, dask="tcp://127.0.0.1:1"), DaskExecutor)


@pytest.fixture(scope="module")
def small_serial():
    sc = scenario_from_dict(small_dict())
    return sc, build_cspace(sc, workers=1)


def test_process_pool_build_is_identical_to_serial(small_serial):
    sc, ref = small_serial
    assert_same_cells(ref, build_cspace(sc, workers=2))
    assert_same_cells(ref, build_cspace(sc, executor=ProcessExecutor(2, chunks_per_worker=1)))


def test_task_payload_survives_pickling(small_serial):
    """What a spawned/forkserver worker or a Dask worker receives (fork shares it instead)."""
    from corral.cspace import build as b

    sc, ref = small_serial
    captured = {}

    class Capture(SerialExecutor):
        def map(self, fn, shared, items, progress=None):
            captured["fn"], captured["shared"], captured["items"] = fn, shared, items
            return super().map(fn, shared, items, progress)

    build_cspace(sc, executor=Capture())
    fn = pickle.loads(pickle.dumps(captured["fn"]))
    shared = pickle.loads(pickle.dumps(captured["shared"]))
    assert fn is b._cell_task
    pieces = [p for it in captured["items"] for p in fn(shared, it)]
    assert len(pieces) == len(ref.cells)
    for p, c in zip(pieces, ref.cells, strict=True):
        assert np.array_equal(p.A, c.A) and np.array_equal(p.V, c.vertices)


def test_dask_local_cluster_build_is_identical_to_serial(small_serial):
    """Through the distributed scheduler: scatter, map, as_completed (in-process workers)."""
    distributed = pytest.importorskip("distributed")
    sc, ref = small_serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        seen = []
        cs = build_cspace(sc, executor=DaskExecutor(client=client),
                          progress=lambda d, t: seen.append(d))
        assert len(client.scheduler_info()["workers"]) == 2
        again = build_cspace(sc, executor=DaskExecutor(client=client))  # same client again
    assert_same_cells(ref, cs)
    assert_same_cells(ref, again)
    assert seen[-1] == len(cs.slices) * len(cs.districts)


@pytest.mark.slow
def test_dask_worker_processes_build_is_identical_to_serial(small_serial):
    distributed = pytest.importorskip("distributed")
    sc, ref = small_serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        ex = DaskExecutor(address=cluster.scheduler_address)
        runs = [build_cspace(sc, executor=ex) for _ in range(2)]
    for cs in runs:
        assert_same_cells(ref, cs)


def test_unreachable_dask_scheduler_is_a_scenario_error(small_serial):
    pytest.importorskip("distributed")
    sc, _ = small_serial
    ex = DaskExecutor(address="tcp://127.0.0.1:9", timeout=1.0)
    with pytest.raises(ScenarioError, match="Dask scheduler"):
        build_cspace(sc, executor=ex)


def test_dask_workers_running_other_code_are_refused(small_serial, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from corral.cspace import parallel

    sc, _ = small_serial
    monkeypatch.setattr(parallel, "_fingerprint_here", lambda: "another corral")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        with pytest.raises(ScenarioError, match="run other corral code"):
            build_cspace(sc, executor=DaskExecutor(client=client))
