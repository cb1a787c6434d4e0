"""Progress reporting modes."""

from __future__ import annotations

import io

from refit_pipeline.pipeline.progress import Progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_openjd_lines_are_monotonic_percentages():
    out, err = io.StringIO(), io.StringIO()
    p = Progress(2, "openjd", stream=err, stdout=out)
    for tid, f in [("a", 0.5), ("a", 1.0), ("b", 0.25), ("b", 0.2)]:
        p.update(tid, f)
    p.finish("a", "done: a")
    p.finish("b", "done: b")
    lines = out.getvalue().splitlines()
    # a task's frames all refit is 99 % of it until its files are written (finish)
    assert lines == ["openjd_progress: 25", "openjd_progress: 49", "openjd_progress: 62", "openjd_status: done: a",
                     "openjd_status: done: b", "openjd_progress: 100"]
    assert err.getvalue() == ""


def test_auto_mode_picks_bar_on_a_terminal_and_lines_otherwise():
    assert Progress(1, "auto", stream=_Tty()).mode == "bar"
    assert Progress(1, "auto", stream=io.StringIO()).mode == "plain"
    tty = _Tty()
    p = Progress(1, "auto", stream=tty)
    p.finish("a", "")
    p.close()
    assert "\r[" in tty.getvalue() and "100.0%" in tty.getvalue()
    plain = io.StringIO()
    p = Progress(1, "plain", stream=plain)
    p.finish("a", "")
    assert plain.getvalue() == "progress: 100% (1/1 tasks done)\n"


def test_plain_lines_agree_with_themselves():
    """100 % comes after the last task's line, never before its files are written; failed tasks
    are counted as failed, not done (issue #29)."""
    plain = io.StringIO()
    p = Progress(2, "plain", stream=plain)
    p.advance("a", 1.0)  # every frame of a refit: not done until written
    p.advance("b", 1.0)
    assert p.percent < 100
    p.finish("a", "done: a (1 frame)")
    p.finish("b", "FAILED: b", failed=True)
    assert plain.getvalue().splitlines() == ["progress: 49% (0/2 tasks done)", "done: a (1 frame)",
                                             "FAILED: b", "progress: 100% (1/2 tasks done, 1 failed)"]


def test_no_tasks_is_complete_and_none_is_silent():
    out, err = io.StringIO(), io.StringIO()
    p = Progress(0, "none", stream=err, stdout=out)
    assert p.percent == 100.0
    p.update("x", 1.0)
    p.status("hi")
    assert out.getvalue() == err.getvalue() == ""


def test_log_lines_do_not_garble_the_bar():
    import logging

    from refit_pipeline.pipeline import logs

    tty = _Tty()
    logs.setup_logging(logging.INFO)
    handler = next(h for h in logging.getLogger("refit_pipeline").handlers if getattr(h, "_refit_pipeline", False))
    handler.setStream(tty)
    try:
        p = Progress(2, "bar", stream=tty)
        p.update("a", 0.5)
        logging.getLogger("refit_pipeline.test").info("hello")
        p.close()
    finally:
        logs.setup_logging(logging.INFO)  # back to sys.stderr
    text = tty.getvalue()
    # the bar is erased, the log line printed on its own line, then the bar redrawn
    assert "\r\033[KINFO hello\n\r[" in text
    assert logs._BarAwareHandler.bar is None
