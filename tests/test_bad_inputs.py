"""The bad-input corpus (tests/bad_inputs/cases.py) through the real CLI, one subprocess per case.

For every case: the documented exit code; exactly one non-empty error line (``-q``: no
progress or info lines; for the two ``validate`` cases, one ``FAIL`` line of the report
on stdout) that matches the case's regex and names the culprit; no traceback; nothing
that claims a refit left behind (no task files, no temporaries, no manifest entry, no
target variant in an assembly, no other file); every source file byte-identical with an
unchanged mtime.

Environment faults are real, and work on a plain Linux CI box: a full disk is
``RLIMIT_FSIZE`` set in the child (SIGXFSZ ignored, so the write fails with EFBIG as it
would with ENOSPC); a read-only output folder is mode 0555, and under root the child
first drops the capabilities that bypass permission bits; a file where the output
folder's parent should be needs nothing special. Concurrent runs are in
test_concurrent_runs.py, kills in test_fault_injection.py.
"""

from __future__ import annotations

import re
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from pxr import Usd

from bad_inputs.cases import CASES, FOLDER, Case, Project, edit_config, make_project
from refit_pipeline.errors import EXIT_INPUT

REPO = Path(__file__).resolve().parents[1]


def run_cli(argv: list[str], *, preexec=None, cwd: Path | None = None, timeout: float = 120
            ) -> subprocess.CompletedProcess:
    """``python -m refit_pipeline -q ARGV`` in a fresh process."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("REFIT_PIPELINE_DEBUG", None)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run([sys.executable, "-m", "refit_pipeline", "-q", *argv], capture_output=True,
                          text=True, encoding="utf-8", errors="replace", env=env, cwd=cwd,
                          preexec_fn=preexec, timeout=timeout)


def source_state(root: Path, out: Path) -> dict[str, tuple[str, int]]:
    """{relative path: (sha256, mtime_ns)} of every file under ``root`` outside ``out``."""
    state = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and out not in p.parents:
            state[p.relative_to(root).as_posix()] = (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
    return state


def refit_claims(out: Path) -> list[str]:
    """Files under ``out`` that claim a refit exists: task files, chunk records, temporaries,
    manifest entries and assembly variants other than the source's."""
    if not out.is_dir():
        return []
    claims = []
    for p in out.rglob("*"):
        rel = p.relative_to(out).as_posix()
        if not p.is_file():
            continue
        if rel == "manifest.json":
            claims += [f"manifest entry {t}" for t in json.loads(p.read_text())["tasks"]]
        elif rel.startswith("garments/") and rel.endswith(".usda") and ".tmp" not in rel and ".probe" not in rel:
            stage = Usd.Stage.Open(str(p))
            vset = stage.GetDefaultPrim().GetVariantSets().GetVariantSet("fit")
            claims += [f"{rel} variant {v}" for v in vset.GetVariantNames() if v != "base"]
        else:  # task files, chunk records, temporaries, one-off outputs: anything else is a claim
            claims.append(rel)
    return sorted(claims)


def build_case(case: Case, tmp_path: Path) -> Project:
    project = make_project(tmp_path / FOLDER.get(case.id, "project"))
    case.build(project)
    return project


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, tuple[Project, dict, subprocess.CompletedProcess]]:
    """Every case built (in this process: pxr authoring), then run two subprocesses at a time.

    {case id: (project, source state before the run, finished process)}
    """
    from concurrent.futures import ThreadPoolExecutor

    built = {}
    for case in CASES:
        project = build_case(case, tmp_path_factory.mktemp(case.id))
        built[case.id] = (project, source_state(project.root, project.out))
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {cid: pool.submit(run_cli, p.argv) for cid, (p, _) in built.items() if p.preexec is None}
        procs = {cid: f.result() for cid, f in futures.items()}
    for cid, (p, _) in built.items():  # preexec_fn is not safe next to threads: these run alone
        if p.preexec is not None:
            try:
                procs[cid] = run_cli(p.argv, preexec=p.preexec)
            except subprocess.SubprocessError as exc:  # e.g. the kernel refused to drop a capability
                procs[cid] = exc
    return {cid: (p, before, procs[cid]) for cid, (p, before) in built.items()}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, corpus):
    project, before, proc = corpus[case.id]
    if isinstance(proc, Exception):
        # only output-dir-read-only under root without CAP_SETPCAP; output-parent-is-a-file
        # and disk-full still check unwritable outputs for real
        pytest.skip(f"cannot set up {case.id} here: {proc}")
    pattern, culprit = case.expand(project)
    stream = proc.stdout if project.stream == "stdout" else proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    if project.stream == "stdout":  # validate: the report's failure lines, then the totals
        lines = [ln for ln in stream.splitlines() if ln.startswith("FAIL ")]
    else:
        lines = [ln for ln in stream.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one error line, got:\n{stream}"
    assert proc.returncode == case.exit_code, stream
    assert pattern.search(lines[0]), f"{lines[0]!r} does not match {pattern.pattern!r}"
    assert culprit in lines[0]
    assert refit_claims(project.out) == []
    assert source_state(project.root, project.out) == before


def test_corpus_covers_the_issue_list():
    """At least 30 cases, in every category issue #9 names."""
    assert len(CASES) >= 30
    assert len({c.id for c in CASES}) == len(CASES)
    needed = {"config", "missing", "prim type", "connectivity", "non-finite", "degenerate", "empty",
              "placement", "units", "frames", "output", "paths", "farm", "one-off"}
    assert needed <= {c.category for c in CASES}


def test_good_project_in_a_path_with_spaces_and_non_ascii(tmp_path):
    """The unbroken project runs cleanly from a folder with spaces and non-ASCII characters."""
    project = make_project(tmp_path / "my assets" / "ñandú 衣服")
    before = source_state(project.root, project.out)
    proc = run_cli(project.argv)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert (project.out / "tasks/shirt/wide.usdc").is_file()
    assert source_state(project.root, project.out) == before


def test_one_bad_file_fails_only_its_tasks(tmp_path):
    """A corrupt garment stage next to a good one: one error line, the good garment is done."""
    project = make_project(tmp_path / "project")
    project.path("garments/jacket.usdc").write_bytes(b"PXR-USDC" + b"\0" * 64)  # truncated crate file
    text = project.config.read_text().replace(
        "solver:", "  jacket: {stage: garments/jacket.usdc, source: base, targets: [wide]}\nsolver:")
    project.config.write_text(text)
    proc = run_cli(project.argv)
    assert proc.returncode == 3
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"error: task jacket__wide: {project.root}/garments/jacket.usdc: cannot open USD stage: "), proc.stderr
    assert (project.out / "tasks/shirt/wide.usdc").is_file() and (project.out / "garments/shirt.usda").is_file()
    assert set(json.loads((project.out / "manifest.json").read_text())["tasks"]) == {"shirt__wide"}
    assert not (project.out / "garments/jacket.usda").exists()


@pytest.mark.parametrize("mode", ["full", "warp"])
def test_an_absurd_target_fails_only_its_own_task_in_every_mode(tmp_path, mode):
    """One rule for a target the refit cannot use (here: 1e30 times the source's size, whose
    closest points leave Embree's float32 range), whatever the solver mode: that target's
    task fails with one line naming its stage (exit 3); the unit's other target is refit."""
    from bad_inputs.cases import BODY, edit_config, set_points

    project = make_project(tmp_path / "project")
    huge = project.path("characters/huge.usdc")
    huge.write_bytes(project.path("characters/wide.usdc").read_bytes())
    set_points(huge, BODY, lambda p: p * 1e30)
    edit_config(project, "garments:", "  huge: {stage: characters/huge.usdc, prim: /Character/Body}\ngarments:")
    edit_config(project, "targets: [wide]", "targets: [wide, huge]")
    edit_config(project, "solver: {max_iterations: 5}", f"solver: {{max_iterations: 5, mode: {mode}}}")
    before = source_state(project.root, project.out)
    proc = run_cli(project.argv)
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: task shirt__huge: frame 1: {huge}:") and "more than 1000 times" in lines[0]
    assert (project.out / "tasks/shirt/wide.usdc").is_file() and not (project.out / "tasks/shirt/huge.usdc").exists()
    assert set(json.loads((project.out / "manifest.json").read_text())["tasks"]) == {"shirt__wide"}
    assert source_state(project.root, project.out) == before


def test_input_problems_are_said_once_per_config_key_before_any_work(tmp_path):
    """A wrong garment prim stops both of its tasks and a target of other connectivity its own:
    `--dry-run` flags the tasks and says each problem once, at its config line, with what the
    stage holds or both bodies' counts; `run` says each once too, naming the tasks it stops."""
    from synthetic_stages import write_baked_character

    project = make_project(tmp_path / "project")
    write_baked_character(project.path("characters/wide2.usdc"), (1.1, 1.0, 1.2))
    write_baked_character(project.path("characters/odd.usdc"), n=5)
    edit_config(project, "  wide: {stage: characters/wide.usdc, prim: /Character/Body}\n",
                "  wide: {stage: characters/wide.usdc, prim: /Character/Body}\n"
                "  wide2: {stage: characters/wide2.usdc, prim: /Character/Body}\n"
                "  odd: {stage: characters/odd.usdc, prim: /Character/Body}\n")
    edit_config(project, "    targets: [wide]\n", "    targets: [wide, wide2]\n"
                "  pants:\n    stage: garments/shirt.usdc\n    prim: /Garment/Shirt\n    source: base\n"
                "    targets: [wide, odd]\n")
    edit_config(project, "    prim: /Garment/Shirt\n    source: base\n    targets: [wide, wide2]",
                "    prim: /Garment/Shrit\n    source: base\n    targets: [wide, wide2]")
    proc = run_cli(["run", str(project.config), "--dry-run"])
    assert proc.returncode == EXIT_INPUT
    rows = {line.split()[1]: line.split()[0] for line in proc.stdout.splitlines()}
    assert rows == {"shirt__wide": "bad-input", "shirt__wide2": "bad-input", "pants__wide": "run",
                    "pants__odd": "bad-input"}
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    cfg = str(project.config)
    assert len(errors) == 2, proc.stderr
    assert re.match(rf"error: {re.escape(cfg)}:\d+:\d+: garments\.shirt\.prim: .*shirt\.usdc: no prim at "
                    r"/Garment/Shrit; /Garment holds /Garment/Shirt", errors[0]), errors
    assert re.match(rf"error: {re.escape(cfg)}:\d+:\d+: characters\.odd: body .*odd\.usdc:/Character/Body \(152 "
                    r"vertices, 150 faces\) does not share connectivity with the source 'base', .*\(98 vertices, "
                    r"96 faces\)", errors[1]), errors
    proc = run_cli(project.argv)
    assert proc.returncode == EXIT_INPUT
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 2 and errors[0].startswith("error: tasks shirt__wide, shirt__wide2: "), proc.stderr
    assert errors[1].startswith("error: task pants__odd: ") and (project.out / "tasks/pants/wide.usdc").is_file()
