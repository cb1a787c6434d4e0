"""Test hooks that make a process really fail where native code can: crash, abort or hang.

Each hook is an environment variable read at the point where the failure is injected (a
stage opened, a refit job or a validate worker started); the crash-isolation tests
(tests/test_crash_isolation.py, tests/test_validate_checks.py) set them. A real SIGSEGV, not an exception, is the point: it proves a
crash below Python costs only the work of the process it hits. Never set them otherwise.
``files.write_step`` has its own hook (a SIGKILL at the N-th write step).
"""

from __future__ import annotations

import os

#: ``[abort:|hang:]TEXT``: any process that opens a stage whose path contains TEXT
READ_FAULT_ENV = "REFIT_PIPELINE_READ_FAULT"
#: ``[abort:|hang:]UNIT``: the process running a refit job of that unit
JOB_FAULT_ENV = "REFIT_PIPELINE_JOB_FAULT"
#: ``[abort:|hang:]TEXT``: a validate worker whose job mentions TEXT
VALIDATE_FAULT_ENV = "REFIT_PIPELINE_VALIDATE_FAULT"

MODES = ("abort", "hang")  # the prefixes a hook's value may carry; without one it is a SIGSEGV


def inject_failure(env: str, subject: str, *, exact: bool = False) -> None:
    """Fail this process as ``env`` (``[abort:|hang:]TEXT``) asks, when TEXT occurs in
    ``subject`` (equals it, with ``exact``); else return at once."""
    spec = os.environ.get(env)
    if not spec:
        return
    mode, sep, text = spec.partition(":")
    if not sep or mode not in MODES:
        mode, text = "segv", spec
    if text and (text == subject if exact else text in subject):
        fail_now(mode)


def fail_now(mode: str) -> None:
    """Hang for an hour (``"hang"``), abort (SIGABRT, ``"abort"``) or crash (SIGSEGV); the
    fault handler is turned off first so that no Python traceback is printed."""
    if mode == "hang":
        import time

        time.sleep(3600)
    import faulthandler

    faulthandler.disable()
    if mode == "abort":
        os.abort()
    faulthandler._sigsegv()
