"""The executor interface: every back end runs each item once and hands outcomes back here.

Real processes and threads (the Dask back end runs against a real cluster in test_farm).
"""

from __future__ import annotations

import os

import pytest

from refit_pipeline.errors import ConfigError
from refit_pipeline.pipeline.executors import SerialExecutor, make_executor
from refit_pipeline.pipeline.executors.local import ProcessExecutor, ThreadExecutor


def square_in_worker(item, report):
    """(item², pid) after reporting progress twice; item 13 raises."""
    if item == 13:
        raise ValueError("unlucky item")
    if report is not None:
        report(f"item{item}", 0.5)
        report(f"item{item}", 0.5)
    return item * item, os.getpid()


def _collect(executor, items):
    done, errors, progress = {}, {}, {}

    def on_done(item, value, error):
        assert item not in done and item not in errors  # each item once
        if error is not None:
            errors[item] = error
        else:
            done[item] = value

    def report(key, delta):
        progress[key] = progress.get(key, 0.0) + delta

    executor.run(square_in_worker, items, on_done, report)
    return done, errors, progress


def test_process_pool_runs_every_item_in_other_processes_and_streams_progress():
    done, errors, progress = _collect(ProcessExecutor(2), [1, 2, 3, 4, 13])
    assert {k: v[0] for k, v in done.items()} == {1: 1, 2: 4, 3: 9, 4: 16}
    assert {pid for _, pid in done.values()} - {os.getpid()}  # not in this process
    assert list(errors) == [13] and isinstance(errors[13], ValueError)  # handed back, not raised
    assert progress == {f"item{i}": 1.0 for i in (1, 2, 3, 4)}


def test_serial_and_threads_run_here():
    done, errors, progress = _collect(SerialExecutor(), [2, 3])
    assert {k: v for k, v in done.items()} == {2: (4, os.getpid()), 3: (9, os.getpid())} and not errors
    done, _, progress = _collect(ThreadExecutor(2), [5, 6, 7])
    assert {k: v[0] for k, v in done.items()} == {5: 25, 6: 36, 7: 49} and len(progress) == 3
    with pytest.raises(ValueError):  # in this process an exception is this process's
        _collect(SerialExecutor(), [13])


def test_make_executor_picks_the_back_end():
    assert isinstance(make_executor("local", workers=1), SerialExecutor)
    pool = make_executor("local", workers=3)
    assert isinstance(pool, ProcessExecutor) and pool.slots == 3 and pool.streams_progress
    with pytest.raises(ConfigError, match="--scheduler"):
        make_executor("dask")
    with pytest.raises(ConfigError, match="unknown executor"):
        make_executor("slurm")
