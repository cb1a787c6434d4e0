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
    for tid, f in [("a", 0.5), ("a", 1.0), ("b", 0.25), ("b", 0.2), ("b", 1.0)]:
        p.update(tid, f)
    p.status("done")
    lines = out.getvalue().splitlines()
    assert lines == ["openjd_progress: 25", "openjd_progress: 50", "openjd_progress: 62",
                     "openjd_progress: 100", "openjd_status: done"]
    assert err.getvalue() == ""


def test_auto_mode_picks_bar_on_a_terminal_and_lines_otherwise():
    assert Progress(1, "auto", stream=_Tty()).mode == "bar"
    assert Progress(1, "auto", stream=io.StringIO()).mode == "plain"
    tty = _Tty()
    p = Progress(1, "auto", stream=tty)
    p.update("a", 1.0)
    p.close()
    assert "\r[" in tty.getvalue() and "100.0%" in tty.getvalue()
    plain = io.StringIO()
    p = Progress(1, "plain", stream=plain)
    p.update("a", 1.0)
    assert plain.getvalue() == "progress: 100% (1/1 tasks)\n"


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
