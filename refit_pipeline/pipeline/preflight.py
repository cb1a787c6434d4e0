"""Read every input stage once in an isolated process before the batch touches it.

A malformed file can crash the USD parser outright (a segfault or an abort, below
Python: no exception to catch). ``run`` opens its inputs in the main process (task keys,
assemblies) and in its workers, so one such file used to take the whole run down. Before
any of that, :func:`check_stages` opens every input stage in ONE worker process
(``python -m refit_pipeline.pipeline.preflight``) that composes it, lists its layers and
reads every attribute value at every time sample, reporting file by file on its stdout.
If the worker dies, the file it was reading is the culprit: it is recorded as crashed,
a new worker takes the remaining files, and the tasks using that file fail with one line
(exit 3) while every other task runs, is recorded and assembled.

Cost on the happy path: one process start and one read of the inputs per command (figures
in docs/BENCHMARKS.md), not one per task. Not covered: a crash that happens only later,
in work the pre-flight does not do (skinning a body at a frame, the engine itself). A file
that hangs the reader for ``REFIT_PIPELINE_READ_TIMEOUT`` seconds (600) is treated like one
that crashes it.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys

from refit_pipeline.errors import InputError, RefitError

log = logging.getLogger(__name__)

#: seconds one file may take to read before the reader is taken as hung and killed
TIMEOUT_ENV = "REFIT_PIPELINE_READ_TIMEOUT"
DEFAULT_TIMEOUT = 600.0
HUNG = "hung"  # _run_worker's exit code for a worker killed on the timeout

_results: dict[str, dict] = {}  # path as given -> {"layers": [...]} | {"error": msg} | {"crashed": msg}


def check_stages(paths) -> dict[str, dict]:
    """Pre-flight every stage in ``paths`` not checked yet in this process; return all results.

    Returns
    -------
    {path as given: result}, result being ``{"layers": [real paths]}`` (readable),
    ``{"error": message}`` (an :class:`InputError` reading it: missing, unparsable,
    damaged values) or ``{"crashed": message}`` (the reader died on it).

    Raises
    ------
    RefitError
        The worker could not run at all (it died before reading any file).
    """
    paths = [str(p) for p in paths]
    todo = sorted(set(paths) - set(_results))
    while todo:
        done, started, code, err = _run_worker(todo)
        _results.update(done)
        if code == 0 and not started:
            todo = [p for p in todo if p not in _results]
            if todo:  # pragma: no cover - the worker always answers for every file
                raise RefitError(f"stage pre-flight did not report on {todo[0]}")
            break
        if started is None and done:  # died between two files: nothing to blame, go on
            todo = [p for p in todo if p not in _results]
            continue
        if started is None:
            raise RefitError(f"the stage pre-flight worker failed before reading any file "
                             f"({_describe_exit(code)}): {err.strip().splitlines()[-1] if err.strip() else ''}")
        if code == HUNG:
            msg = (f"{started}: the USD reader did not finish reading this file in "
                   f"{float(os.environ.get(TIMEOUT_ENV) or DEFAULT_TIMEOUT):g} s (hung?); its tasks are skipped")
        else:
            msg = f"{started}: the USD reader crashed on this file ({_describe_exit(code)}); its tasks are skipped"
        log.debug("%s", msg)  # each task using it reports the line
        _results[started] = {"crashed": msg}
        todo = [p for p in todo if p not in _results]
    return {p: _results[p] for p in paths}


def layer_files(path: str) -> list[str]:
    """Real paths of the layers ``path`` uses, as found by the pre-flight.

    Raises
    ------
    InputError
        The stage cannot be read, or the reader crashed on it (message names the file).
    """
    res = check_stages([path])[str(path)]
    if "layers" not in res:
        raise InputError(res.get("error") or res["crashed"])
    return list(res["layers"])


def crashed(path: str) -> bool:
    """Whether the pre-flight reader crashed on ``path`` (only files checked in this process)."""
    return "crashed" in _results.get(str(path), {})


def _describe_exit(code) -> str:
    if isinstance(code, int) and code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def _run_worker(paths: list[str]):
    """One worker over ``paths``: (results, file being read when it died or hung, exit code, stderr).

    A file that takes longer than ``REFIT_PIPELINE_READ_TIMEOUT`` seconds (default 600) to
    read is taken as hanging the reader: the worker is killed (exit code ``HUNG``).
    """
    import threading
    import time

    env = dict(os.environ, PYTHONIOENCODING="utf-8")
    timeout = float(os.environ.get(TIMEOUT_ENV) or DEFAULT_TIMEOUT)
    proc = subprocess.Popen([sys.executable, "-m", "refit_pipeline.pipeline.preflight"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, encoding="utf-8",
                            errors="replace", env=env)
    lines: list[str] = []
    err: list[str] = []
    last = [time.monotonic()]

    def pump(stream, into, touch):
        for line in stream:
            into.append(line)
            if touch:
                last[0] = time.monotonic()

    readers = [threading.Thread(target=pump, args=(proc.stdout, lines, True), daemon=True),
               threading.Thread(target=pump, args=(proc.stderr, err, False), daemon=True)]
    for r in readers:
        r.start()
    proc.stdin.write(json.dumps(paths))
    proc.stdin.close()
    hung = False
    while proc.poll() is None:
        # the clock runs per file; before the first line (imports) a slow start is not a hang
        if time.monotonic() - last[0] > (timeout if lines else max(timeout, 120.0)):
            proc.kill()
            hung = True
        time.sleep(0.02)
    for r in readers:
        r.join()
    done, started = {}, None
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if "start" in rec:
            started = rec["start"]
        elif "path" in rec:
            done[rec["path"]] = rec["result"]
            started = None
    return done, started, HUNG if hung else proc.returncode, "".join(err)


def _read_stage(path: str) -> dict:
    """Open, compose and read every value of one stage (in the worker)."""
    from pxr import Usd

    from refit_pipeline.usd.stage import open_stage, usd_read_errors

    try:
        stage = open_stage(path)
        with usd_read_errors(path):
            layers = sorted({layer.realPath for layer in stage.GetUsedLayers() if layer.realPath})
            for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)):
                for attr in prim.GetAttributes():
                    attr.Get()
                    for t in attr.GetTimeSamples():
                        attr.Get(t)
    except InputError as exc:
        return {"error": str(exc)}
    return {"layers": layers}


def main() -> int:
    logging.basicConfig(level=logging.ERROR)  # warnings are the main process's to report
    paths = json.loads(sys.stdin.read())
    out = sys.stdout
    for path in paths:
        out.write(json.dumps({"start": path}) + "\n")
        out.flush()
        out.write(json.dumps({"path": path, "result": _read_stage(path)}) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
