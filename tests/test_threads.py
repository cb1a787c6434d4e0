"""`--threads N` limits the BLAS and OpenMP pools already loaded in the process, and USD's."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

SCRIPT = """
import json
import numpy, scipy.linalg, cvxopt.cholmod  # the engine's BLAS libraries, loaded as a task loads them
from pxr import Work
from threadpoolctl import threadpool_info

before = [i["num_threads"] for i in threadpool_info()]
from refit_pipeline.pipeline.threads import limit_threads
limit_threads(1)
print(json.dumps({"before": before, "after": [i["num_threads"] for i in threadpool_info()],
                  "apis": [i["internal_api"] for i in threadpool_info()], "usd": Work.GetConcurrencyLimit()}))
"""


def test_limit_threads_reaches_every_loaded_pool():
    env = dict(os.environ, OMP_NUM_THREADS="2", OPENBLAS_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert "openblas" in got["apis"] and max(got["before"]) == 2  # numpy's and scipy's OpenBLAS at least
    assert got["after"] == [1] * len(got["before"])
    assert got["usd"] == 1


def test_the_engine_runs_helper_threads_only_within_its_budget(monkeypatch):
    """A slot of one core (`--threads 1`, or one of two local workers on two cores) gets no second thread."""
    import numpy as np
    import scipy.sparse as sp

    from refit_pipeline.geometry import concurrency, rays
    from refit_pipeline.geometry.solver import SPDSolver

    from geometry_fixtures import body_sphere

    started = []
    real = concurrency.threading.Thread

    class Counted(real):
        def start(self):
            started.append(self.name)
            super().start()

    monkeypatch.setattr(concurrency.threading, "Thread", Counted)  # every helper thread starts there
    a = sp.diags([np.full(999, -1.0), np.full(1000, 3.0), np.full(999, -1.0)], [-1, 0, 1]).tocsr()
    body = body_sphere(24, 12)
    q = np.random.default_rng(0).uniform(-1.5, 1.5, size=(6000, 3))
    answers = []
    for budget in (1, 2):
        concurrency.set_thread_budget(budget)
        try:
            solver = SPDSolver(a, backend="cvxopt", background=True)
            assert (solver._pending is not None) == (budget == 2 and solver._direct is not None)
            answers.append((solver.solve(np.ones(1000)), rays.points_inside(body, q)))
        finally:
            concurrency.set_thread_budget(None)
        assert started == ([] if budget == 1 else ["refit-factor", "refit-rays"])
    np.testing.assert_array_equal(answers[0][0], answers[1][0])
    np.testing.assert_array_equal(answers[0][1], answers[1][1])


def test_the_thread_budget_comes_from_the_pipeline(monkeypatch):
    from refit_pipeline.geometry import concurrency
    from refit_pipeline.pipeline.executors.local import thread_env

    monkeypatch.delenv("REFIT_PIPELINE_THREADS", raising=False)
    assert concurrency.thread_budget() == (os.cpu_count() or 1)
    monkeypatch.setenv("REFIT_PIPELINE_THREADS", "1")
    assert not concurrency.helper_threads()
    monkeypatch.setenv("REFIT_PIPELINE_THREADS", "junk")
    assert concurrency.thread_budget() == (os.cpu_count() or 1)
    assert thread_env(4, threads=3)["REFIT_PIPELINE_THREADS"] == "3"  # workers inherit --threads


def test_a_helper_threads_error_reaches_its_caller():
    from refit_pipeline.geometry.concurrency import in_thread

    assert in_thread(lambda: 6 * 7, "refit-test").result() == 42
    failing = in_thread(lambda: [][1], "refit-test")
    with pytest.raises(IndexError):
        failing.result()


def test_targets_of_a_frame_refit_side_by_side_in_order():
    import threading

    from refit_pipeline.errors import InputError
    from refit_pipeline.pipeline.execute import _each_target

    met = threading.Barrier(2, timeout=10)  # passes only if two refits run at the same time

    def refit_to(name):
        if name in ("a", "b"):
            met.wait()
        if name == "bad":
            raise InputError("non-finite points")

    got = list(_each_target(refit_to, ["a", "b", "bad", "c"], 2))
    assert [n for n, _ in got] == ["a", "b", "bad", "c"]
    assert [e is None for _, e in got] == [True, True, False, True] and isinstance(got[2][1], InputError)
    seen = []  # one at a time: in the caller's thread
    assert list(_each_target(lambda name: seen.append(threading.get_ident()), ["c", "d"], 1)) == [("c", None),
                                                                                                 ("d", None)]
    assert seen == [threading.get_ident()] * 2


def test_frames_or_their_targets_refit_side_by_side_within_the_budget_in_order():
    import threading

    from refit_pipeline.geometry.concurrency import set_thread_budget
    from refit_pipeline.pipeline.execute import _each_frame

    met = threading.Barrier(2, timeout=10)
    calls = []

    def refit_frame(t, prepared, names, side_by_side):
        assert prepared == ("prepared", t)
        if t in (1.0, 2.0):
            met.wait()  # frames 1 and 2 at the same time, or a BrokenBarrierError
        calls.append((t, tuple(names), side_by_side))
        return {n: t for n in names}

    def prepare(t):
        return ("prepared", t)

    def by_side(t, prepared, names, k):
        return {n: k for n in names}

    three = ["child", "elder", "teen"]  # 3 targets do not divide among 2 threads: frames side by side
    alive = ["child", "elder"]
    try:
        set_thread_budget(2)
        got = list(_each_frame(prepare, refit_frame, [1.0, 2.0, 3.0], lambda: list(three)))
        # 2 targets do: one frame after the other, its targets side by side (they share its factor)
        paired = list(_each_frame(prepare, by_side, [4.0, 5.0], lambda: list(alive)))
        set_thread_budget(1)  # one frame after the other, each to the targets still standing
        seq = []
        for t, done in _each_frame(prepare, by_side, [4.0, 5.0], lambda: list(alive)):
            seq.append((t, done))
            if "elder" in alive:
                alive.remove("elder")  # it failed at frame 4: frame 5 refits the child alone
        set_thread_budget(2)  # a single frame: its targets side by side
        single = list(_each_frame(prepare, lambda t, p, names, k: {"side_by_side": k}, [6.0], lambda: list(alive)))
    finally:
        set_thread_budget(None)
    assert [t for t, _ in got] == [1.0, 2.0, 3.0] and all(done == dict.fromkeys(three, t) for t, done in got)
    assert sorted(k for _, _, k in calls) == [1, 1, 1]  # side by side, each frame's targets one at a time
    assert paired == [(4.0, {"child": 2, "elder": 2}), (5.0, {"child": 2, "elder": 2})]
    assert seq == [(4.0, {"child": 1, "elder": 1}), (5.0, {"child": 1})]
    assert single == [(6.0, {"side_by_side": 2})]


def test_the_next_frame_is_prepared_while_a_frame_refits_and_its_error_waits_for_its_turn():
    """One frame at a time (targets side by side), frame t + 1's preparation runs beside frame
    t's refits; a preparation's error is raised once the frames before it are yielded."""
    import threading

    from refit_pipeline.errors import InputError
    from refit_pipeline.geometry.concurrency import set_thread_budget
    from refit_pipeline.pipeline.execute import _each_frame

    met = threading.Barrier(2, timeout=10)  # passes only if prepare(2) runs during refit_frame(1)
    prepared_in = []

    def prepare(t):
        prepared_in.append(threading.current_thread().name)
        if t == 2.0:
            met.wait()
        if t == 3.0:
            raise InputError("frame 3 is damaged")
        return t

    def refit_frame(t, prepared, names, side_by_side):
        if t == 1.0:
            met.wait()
        return {n: (prepared, side_by_side) for n in names}

    got = []
    try:
        set_thread_budget(2)
        with pytest.raises(InputError, match="frame 3"):
            for item in _each_frame(prepare, refit_frame, [1.0, 2.0, 3.0, 4.0], lambda: ["a", "b"]):
                got.append(item)
    finally:
        set_thread_budget(None)
    assert got == [(1.0, {"a": (1.0, 2), "b": (1.0, 2)}), (2.0, {"a": (2.0, 2), "b": (2.0, 2)})]
    assert len(prepared_in) == 3 and prepared_in[1:] == ["refit-prepare"] * 2  # frame 4 never prepared


def test_an_error_drops_the_frames_not_started_yet():
    import time

    from refit_pipeline.geometry.concurrency import set_thread_budget
    from refit_pipeline.pipeline.execute import _each_frame

    started = []

    def refit_frame(t, prepared, names, side_by_side):
        started.append(t)
        if t == 1.0:
            raise RuntimeError("a bug at frame 1")
        time.sleep(0.05)
        return {}

    try:
        set_thread_budget(2)
        with pytest.raises(RuntimeError, match="frame 1"):
            list(_each_frame(lambda t: t, refit_frame, [float(t) for t in range(1, 41)], lambda: ["a", "b", "c"]))
    finally:
        set_thread_budget(None)
    assert len(started) < 10  # the other 39 frames were not all run first


def test_inside_tests_on_one_body_from_several_threads_give_one_answer():
    """Refits side by side share a body pose's ray caster (rays.body_rays): casts from four
    threads at once answer as one thread does."""
    import threading

    import numpy as np

    from refit_pipeline.geometry.rays import BodyRays

    from geometry_fixtures import body_sphere

    body = body_sphere(48, 24)
    rng = np.random.default_rng(7)
    batches = [rng.normal(scale=0.7, size=(6000, 3)) for _ in range(4)]
    rays = BodyRays(body)
    expected = [rays.inside(b) for b in batches]
    for b, e in zip(batches, expected):  # the unit sphere's answer away from its facets
        r = np.linalg.norm(b, axis=1)
        clear = np.abs(r - 1.0) > 0.02
        assert np.array_equal(e[clear], r[clear] < 1.0) and 0.2 < e.mean() < 0.8
    mismatches = []

    def check(k):
        for _ in range(5):
            if not np.array_equal(rays.inside(batches[k]), expected[k]):
                mismatches.append(k)

    threads = [threading.Thread(target=check, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert mismatches == []
