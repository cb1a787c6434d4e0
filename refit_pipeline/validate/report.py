"""Validation results: the model, a short human summary, JUnit XML and JSON.

One :class:`CheckResult` is one check on one prim at one frame (or once per prim when
the check does not depend on time). JUnit gets one test case per check × prim × frame,
grouped in one test suite per subject (``inputs.garment.tshirt``,
``outputs.tshirt.child``...), with names unique inside their suite as GitLab and
Jenkins expect.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field

from refit_pipeline.errors import EXIT_OK, EXIT_VALIDATION
from refit_pipeline.files import write_text_atomic

PASS, WARN, FAIL = "pass", "warn", "fail"
SKIP = "skip"  # the check could not run and that is not a finding (e.g. an output with no record)
WAIVED = "waived"  # a failure or warning the project waives for its inputs, with the reason (never fails)
_RANK = {SKIP: -1, PASS: 0, WAIVED: 0.5, WARN: 1, FAIL: 2}


@dataclass
class CheckResult:
    """One check on one prim at one frame.

    Attributes
    ----------
    check : validator or gate name, e.g. ``refitPipeline:DegenerateFaces``
    status : "pass", "warn", "fail", "skip" (not checked, said why: never a failure) or
        "waived" (a failure or warning of a check the config waives for inputs; the message
        starts with the reason)
    subject : what the check is about, e.g. ``inputs.garment.tshirt``, ``outputs.tshirt.child``
    asset : the file checked
    prim : prim path ("" for the stage as a whole)
    frame : time code as text ("1", "default"), "" when not per frame
    message : what is wrong (or the measured value for a pass)
    value, limit : measured figure and its gate, for quality gates
    """

    check: str
    status: str
    subject: str
    asset: str
    prim: str = ""
    frame: str = ""
    message: str = ""
    value: float | None = None
    limit: float | None = None

    def key(self) -> tuple[str, str, str, str]:
        return self.subject, self.check, self.prim, self.frame

    def test_name(self) -> str:
        name = self.check + (f" {self.prim}" if self.prim else "")
        return name + (f" @ frame {self.frame}" if self.frame else "")


@dataclass
class Report:
    """All results of a ``validate`` run."""

    target: str
    results: list[CheckResult] = field(default_factory=list)
    seconds: float = 0.0
    strict: bool = False

    def add(self, result: CheckResult) -> None:
        self.results.append(result)

    def extend(self, results) -> None:
        self.results.extend(results)

    def waive(self, waivers: dict[str, str], subjects: str = "") -> set[str]:
        """Mark failures and warnings of the ``waivers`` checks ({check: reason}) as waived,
        on subjects starting with ``subjects``; returns the checks that waived something."""
        used = set()
        for r in self.results:
            if r.check in waivers and r.status in (FAIL, WARN) and r.subject.startswith(subjects):
                r.status = WAIVED
                r.message = f"waived ({waivers[r.check]}): {r.message}"
                used.add(r.check)
        return used

    def merged(self) -> list[CheckResult]:
        """Results with one entry per (subject, check, prim, frame): worst status wins,
        messages are joined. Keeps the first-seen order."""
        out: dict[tuple, CheckResult] = {}
        for r in self.results:
            k = r.key()
            if k not in out:
                out[k] = CheckResult(**asdict(r))
                continue
            m = out[k]
            if _RANK[r.status] > _RANK[m.status]:
                m.status, m.value, m.limit = r.status, r.value, r.limit
                m.message = r.message + ("; " + m.message if m.message and m.status != PASS else "")
            elif r.status != PASS and r.message and r.message not in m.message:
                m.message = (m.message + "; " if m.message else "") + r.message
        return list(out.values())

    def counts(self) -> dict[str, int]:
        c = {PASS: 0, WARN: 0, FAIL: 0, SKIP: 0, WAIVED: 0}
        for r in self.merged():
            c[r.status] += 1
        return c

    def failed(self, r: CheckResult) -> bool:
        return r.status == FAIL or (self.strict and r.status == WARN)

    @property
    def exit_code(self) -> int:
        """0 clean, 1 failures (or warnings with ``strict``)."""
        return EXIT_VALIDATION if any(self.failed(r) for r in self.merged()) else EXIT_OK

    # -- writers ------------------------------------------------------------------------

    def summary(self, limit: int = 40) -> str:
        """A few lines: every failure, warning and skip (up to ``limit``), then the totals."""
        lines = []
        problems = [r for r in self.merged() if r.status != PASS]
        problems.sort(key=lambda r: -_RANK[r.status])
        for r in problems[:limit]:
            where = f"{r.asset}:{r.prim}" if r.prim else r.asset
            frame = f" frame {r.frame}" if r.frame else ""
            tag = "FAIL" if self.failed(r) else {SKIP: "info", WAIVED: "waived"}.get(r.status, "warn")
            lines.append(f"{tag} [{r.subject}] {r.check} {where}{frame}: {r.message}")
        if len(problems) > limit:
            lines.append(f"... and {len(problems) - limit} more (see --json / --junit)")
        c = self.counts()
        verdict = "FAILED" if self.exit_code else "ok"
        lines.append(f"validate {self.target}: {verdict}: {sum(c.values())} checks, {c[FAIL]} failed, "
                     f"{c[WARN]} warnings{' (strict: warnings fail)' if self.strict else ''}, "
                     + (f"{c[SKIP]} skipped, " if c[SKIP] else "") + (f"{c[WAIVED]} waived, " if c[WAIVED] else "")
                     + f"{self.seconds:.1f} s")
        return "\n".join(lines)

    def to_json(self) -> dict:
        c = self.counts()
        return {"version": 1, "target": self.target, "strict": self.strict, "exit_code": self.exit_code,
                "seconds": round(self.seconds, 3), "counts": c,
                "results": [asdict(r) for r in self.merged()]}

    def junit_tree(self) -> ET.ElementTree:
        merged = self.merged()
        suites: dict[str, list[CheckResult]] = {}
        for r in merged:
            suites.setdefault(r.subject, []).append(r)
        total_fail = sum(self.failed(r) for r in merged)
        root = ET.Element("testsuites", name="refit-pipeline validate", tests=str(len(merged)),
                          failures=str(total_fail), errors="0",
                          skipped=str(sum(r.status in (SKIP, WAIVED) for r in merged)),
                          time=f"{self.seconds:.3f}")
        for subject, results in suites.items():
            fails = sum(self.failed(r) for r in results)
            skips = sum(r.status in (SKIP, WAIVED) for r in results)
            suite = ET.SubElement(root, "testsuite", name=subject, tests=str(len(results)),
                                  failures=str(fails), errors="0", skipped=str(skips))
            seen: set[str] = set()
            for r in results:
                name = r.test_name()
                n, i = name, 2
                while n in seen:  # merged() makes keys unique; guard against equal renderings
                    n, i = f"{name} #{i}", i + 1
                seen.add(n)
                case = ET.SubElement(suite, "testcase", classname=subject, name=n, file=r.asset)
                if self.failed(r):
                    f = ET.SubElement(case, "failure", message=r.message[:500], type=r.check)
                    f.text = _detail(r)
                elif r.status == WARN:
                    ET.SubElement(case, "system-out").text = "warning: " + _detail(r)
                elif r.status in (SKIP, WAIVED):
                    ET.SubElement(case, "skipped", message=r.message[:500]).text = _detail(r)
        ET.indent(root)
        return ET.ElementTree(root)

    def write_junit(self, path: str | os.PathLike) -> None:
        tree = self.junit_tree()
        write_text_atomic(path, ET.tostring(tree.getroot(), encoding="unicode", xml_declaration=True) + "\n")

    def write_json(self, path: str | os.PathLike) -> None:
        write_text_atomic(path, json.dumps(self.to_json(), indent=2) + "\n")


def _detail(r: CheckResult) -> str:
    parts = [r.message, f"asset: {r.asset}"]
    if r.prim:
        parts.append(f"prim: {r.prim}")
    if r.frame:
        parts.append(f"frame: {r.frame}")
    if r.value is not None:
        parts.append(f"value: {r.value:.6g}" + (f" (limit {r.limit:.6g})" if r.limit is not None else ""))
    return "\n".join(parts)
