"""`refit-pipeline report`: a real run on synthetic stages, its report, and that report in Chromium."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from browser import find_browser, load_page, open_view3d
from conftest import SYNTHETIC_CONFIG, tree_hashes
from refit_pipeline.cli import main
from refit_pipeline.errors import ConfigError
from refit_pipeline.report import SIGNATURE, build_report
from refit_pipeline.report.pictures import GARMENT_COLORS, SKIN
from synthetic_stages import write_sample_like_set


@pytest.fixture(scope="module")
def refit_run(tmp_path_factory):
    """A finished run of the synthetic config (shirt + jacket to wide and tall, 3 frames)."""
    root = tmp_path_factory.mktemp("report_run")
    write_sample_like_set(root)
    config = root / "config.yaml"
    config.write_text(SYNTHETIC_CONFIG)
    assert main(["-q", "run", str(config), "--progress", "none"]) == 0
    return root, config


@pytest.fixture(scope="module")
def report(refit_run):
    root, config = refit_run
    out = root / "report"
    assert main(["-q", "report", str(config), "-o", str(out)]) == 0
    return out


def _srcs(html: str) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', html)


def test_report_numbers_are_validates_numbers(refit_run, report, tmp_path):
    """The badges gate on exactly what `validate` gates on: same value per garment x target x frame."""
    root, config = refit_run
    vjson = tmp_path / "v.json"
    assert main(["-q", "validate", str(config), "--outputs", "--json", str(vjson)]) == 0
    names = {"refitPipeline:EdgeDistortion": "edge_distortion_p95", "refitPipeline:InsideBody": "inside_percent",
             "refitPipeline:TightnessDeviation": "tightness_deviation_p95"}
    expected = {}
    for r in json.loads(vjson.read_text())["results"]:
        if r["check"] in names:
            _, garment, target = r["subject"].split(".")
            expected[(garment, target, r["frame"], names[r["check"]])] = r["value"]
    got = {}
    data = json.loads((report / "report.json").read_text())
    for g in data["garments"]:
        for c in g["cells"]:
            for k, v in c["values"].items():
                got[(g["name"], c["target"], c["frame"], k)] = v
    assert set(got) == set(expected) and len(got) == 2 * 2 * 3 * 3  # garments x targets x frames x metrics
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k


def test_every_refit_has_pictures_showing_garment_and_body(report):
    html = (report / "index.html").read_text()
    srcs = _srcs(html)
    tiles = [s for s in srcs if s.endswith("_tile.png")]
    assert len(tiles) == 2 * 2 * 3  # one tile per garment x target x frame
    for s in srcs:
        assert (report / s).is_file(), s
    skin = np.array(SKIN) * 255
    for s in tiles:
        garment_rgb = np.array(GARMENT_COLORS[0 if "/shirt/" in s else 1]) * 255  # colours in config order
        im = np.asarray(Image.open(report / s)).astype(float)
        w = (im.shape[1] - 4) // 3
        for panel in (im[:, :w], im[:, w + 2:2 * w + 2]):  # source, refit (shaded)
            lit = panel.reshape(-1, 3)
            lit = lit[lit.sum(1) < 3 * 250]  # not background
            assert len(lit) > 0.2 * panel.shape[0] * panel.shape[1]  # the framed garment fills the view
            # shaded colours are the base colour times a shade factor: compare hue directions
            hue = lit / np.linalg.norm(lit, axis=1, keepdims=True)
            on_garment = hue @ (garment_rgb / np.linalg.norm(garment_rgb)) > 0.999
            on_body = hue @ (skin / np.linalg.norm(skin)) > 0.999
            assert on_garment.mean() > 0.3, s
            assert on_body.any(), s  # the body shows around the garment


def test_an_animation_is_played_with_its_popping(report):
    """Three frames or more make an animation: one animated PNG per garment and target with
    every frame, and the popping figures beside it in the page and report.json."""
    data = json.loads((report / "report.json").read_text())
    html = (report / "index.html").read_text()
    for g in data["garments"]:
        assert len(g["frames"]) == 3
        assert sorted(p["target"] for p in g["playback"]) == sorted({c["target"] for c in g["cells"]})
        for p in g["playback"]:
            with Image.open(report / p["image"]) as im:
                assert im.format == "PNG" and getattr(im, "is_animated", False) and im.n_frames == 3
            assert 0 <= p["pop_p99_percent"] <= p["pop_max_percent"] < 100
            assert p["worst_frames"] in (["1", "2"], ["2", "3"])
            assert p["image"] in _srcs(html)
            assert f"popping p99 {p['pop_p99_percent']:.3f} %" in html


def test_links_point_at_the_usd_outputs(refit_run, report):
    root, _ = refit_run
    html = (report / "index.html").read_text()
    hrefs = set(re.findall(r'<a href="([^"#]+)"', html))
    usd = {h for h in hrefs if h.endswith((".usda", ".usdc"))}
    assert {(report / h).resolve() for h in usd} == {
        *(root / "out" / "garments").glob("*.usda"), *(root / "out" / "tasks").rglob("*.usdc")}
    for h in hrefs - usd:
        assert (report / h).is_file(), h  # detail sheets


def test_worst_cases_come_first(report):
    data = json.loads((report / "report.json").read_text())
    cells = [c for g in data["garments"] for c in g["cells"]]

    def severity(c):
        return max(c["values"][k] / c["limits"][k] for k in c["values"])

    html = (report / "index.html").read_text()
    worst = html[html.index('id="worst"'):html.index('<h2 id="g-')]
    shown = re.findall(r'img/([^/]+)/([^"]+)_f([^_"]+)_strip\.png', worst)
    assert len(shown) == min(6, len(cells))
    ranked = sorted(cells, key=severity, reverse=True)
    by_key = {(g["name"], c["target"], c["frame"]): c for g in data["garments"] for c in g["cells"]}
    sev = [severity(by_key[k]) for k in shown]
    assert sev == sorted(sev, reverse=True) and sev[0] == severity(ranked[0])


def test_rebuilt_report_is_byte_identical(refit_run, report):
    _, config = refit_run
    before = tree_hashes(report)
    assert main(["-q", "report", str(config), "-o", str(report)]) == 0
    assert tree_hashes(report) == before


def test_workers_give_the_same_bytes(refit_run, report, tmp_path):
    _, config = refit_run
    before = tree_hashes(report)
    assert main(["-q", "report", str(config), "-o", str(report), "--workers", "2"]) == 0
    assert tree_hashes(report) == before


def test_report_replaces_an_earlier_report_and_nothing_else(refit_run, tmp_path):
    _, config = refit_run
    out = tmp_path / "r"
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "tall"]) == 0
    srcs = _srcs((out / "index.html").read_text())
    assert srcs and all("wide_" not in s for s in srcs)
    assert {p.name for p in out.rglob("*wide*")} == set()  # the old report's images went with it
    assert not list(tmp_path.glob(".r.*"))  # no temporary folders left
    _assert_signed(out)


def _assert_signed(folder):
    """``folder`` holds a signature listing exactly every other file and folder in it."""
    sig = json.loads((folder / SIGNATURE).read_text())
    assert sig["tool"] == "refit-pipeline report" and sig["format"] == 1
    on_disk = sorted(p.relative_to(folder).as_posix() + ("/" if p.is_dir() else "")
                     for p in folder.rglob("*") if p.name != SIGNATURE)
    assert sig["entries"] == on_disk and "index.html" in on_disk and "report.json" in on_disk


def test_not_a_report_folder_is_refused(refit_run, tmp_path, capsys):
    _, config = refit_run
    out = tmp_path / "docs"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["-q", "report", str(config), "-o", str(out)]) == 2  # a bad -o: usage
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "not a report folder" in err[0]
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert not list(tmp_path.glob(".docs.*"))


def test_report_into_the_refit_outputs_is_refused(refit_run, capsys):
    root, config = refit_run
    before = tree_hashes(root / "out")
    assert main(["-q", "report", str(config), "-o", str(root / "out")]) == 2
    assert "must not be" in capsys.readouterr().err
    assert tree_hashes(root / "out") == before


def _refused(argv, capsys, folder) -> str:
    """Run ``report`` expecting the usage exit code and one line naming ``folder``; return the line."""
    assert main(["-q", "report", *map(str, argv)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(folder) in err[0] and "Traceback" not in err[0], err
    return err[0]


def test_folder_with_an_index_html_and_user_files_is_kept(refit_run, tmp_path, capsys):
    """A wiki or project folder with its own index.html is not a report: refused, every byte kept."""
    _, config = refit_run
    wiki = tmp_path / "wiki"
    (wiki / "notes").mkdir(parents=True)
    (wiki / "index.html").write_text("<html>team wiki</html>")
    (wiki / "README.md").write_text("keep me")
    (wiki / "notes" / "monday.md").write_text("minutes")
    before = tree_hashes(wiki)
    line = _refused([config, "-o", wiki], capsys, wiki)
    assert "not a report folder this tool wrote" in line and "README.md" in line and "notes/" in line
    assert tree_hashes(wiki) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wiki"]  # no temporary or .old sibling


@pytest.fixture
def project_copy(refit_run, tmp_path):
    """The run's config and stages copied to ``tmp_path/project``, each folder with an index.html
    (a README page); the refits stay where the run wrote them (``--output-dir``)."""
    root, _ = refit_run
    project = tmp_path / "project"
    shutil.copytree(root, project, ignore=lambda d, names: [n for n in names if n == "out" or "report" in n])
    for folder in (tmp_path, project, project / "garments"):
        (folder / "index.html").write_text("<html>README</html>")
    return project, root / "out"


@pytest.mark.parametrize("where", ["config folder", "stage folder", "link to the config folder",
                                   "parent of the config folder"])
def test_folder_holding_the_inputs_is_refused(project_copy, tmp_path, capsys, where):
    """-o the project itself (`-o "$PWD"`), a stage folder, a link to one or an ancestor: nothing removed."""
    project, refits = project_copy
    out = {"config folder": project, "stage folder": project / "garments",
           "link to the config folder": tmp_path / "link", "parent of the config folder": tmp_path}[where]
    if where.startswith("link"):
        out.symlink_to(project, target_is_directory=True)
    before = tree_hashes(tmp_path)
    line = _refused([project / "config.yaml", "--output-dir", refits, "-o", out], capsys, out)
    assert "must not hold the run's inputs" in line
    assert tree_hashes(tmp_path) == before
    assert {p.name for p in tmp_path.iterdir()} <= {"index.html", "project", "link"}  # no temporary or .old


def test_report_folder_with_a_user_file_is_refused_next_time(refit_run, tmp_path, capsys):
    _, config = refit_run
    out = tmp_path / "r"
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    (out / "notes.txt").write_text("my notes")
    (out / "img" / "shirt" / "marked_up.png").write_bytes(b"not the report's")
    before = tree_hashes(out)
    line = _refused([config, "-o", out, "--target", "wide"], capsys, out)
    assert "did not write" in line and "notes.txt" in line and "img/shirt/marked_up.png" in line
    assert tree_hashes(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_an_empty_folder_is_used(refit_run, tmp_path):
    _, config = refit_run
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    _assert_signed(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]


def test_a_file_at_the_report_path_is_refused(refit_run, tmp_path):
    _, config = refit_run
    out = tmp_path / "report"
    out.write_text("a file")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        build_report(config, out)
    assert out.read_text() == "a file"


def _unsign(refit_run, tmp_path) -> Path:
    """A report as an older version wrote it: index.html, report.json, img/, no signature and
    no players or 3D views (those came with signatures)."""
    _, config = refit_run
    out = tmp_path / "old"
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    (out / SIGNATURE).unlink()
    shutil.rmtree(out / "3d")
    data = json.loads((out / "report.json").read_text())
    for section in data["garments"]:
        for p in section.pop("playback"):
            (out / p["image"]).unlink()
        for c in section["cells"]:
            c.pop("view3d")
    (out / "report.json").write_text(json.dumps(data))
    return out


def test_a_report_of_an_older_version_is_replaced(refit_run, tmp_path):
    _, config = refit_run
    out = _unsign(refit_run, tmp_path)
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "tall"]) == 0
    _assert_signed(out)
    assert not list(out.rglob("*wide*"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]


@pytest.mark.parametrize("change", ["extra image", "foreign report.json", "extra top-level file"])
def test_an_older_report_with_anything_else_is_refused(refit_run, tmp_path, capsys, change):
    _, config = refit_run
    out = _unsign(refit_run, tmp_path)
    if change == "extra image":
        (out / "img" / "mine.png").write_bytes(b"png")
    elif change == "foreign report.json":
        (out / "report.json").write_text(json.dumps({"title": "my own page"}))
    else:
        (out / "TODO").write_text("x")
    before = tree_hashes(out)
    assert "not a report folder this tool wrote" in _refused([config, "-o", out], capsys, out)
    assert tree_hashes(out) == before


def test_a_file_dropped_in_during_the_swap_is_kept(refit_run, tmp_path, monkeypatch, caplog):
    """The old report is deleted entry by entry from what was checked: a file added after the check stays."""
    import refit_pipeline.report.folder as report_mod

    _, config = refit_run
    out = tmp_path / "r"
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    checked = report_mod._replaceable
    calls = []

    def check_then_drop(final):
        found = checked(final)
        calls.append(final)
        if len(calls) == 2:  # the check right before the swap: a user saves a file just after it
            (final / "late.txt").write_text("saved just now")
        return found

    monkeypatch.setattr(report_mod, "_replaceable", check_then_drop)
    assert main(["-q", "report", str(config), "-o", str(out), "--target", "wide"]) == 0
    assert len(calls) == 2
    _assert_signed(out)
    kept = [p for p in tmp_path.iterdir() if p.name != "r"]
    assert len(kept) == 1 and kept[0].name.startswith(".r.old-")
    assert [p.relative_to(kept[0]).as_posix() for p in kept[0].rglob("*")] == ["late.txt"]
    assert (kept[0] / "late.txt").read_text() == "saved just now"
    assert "kept aside" in caplog.text


def test_missing_refits_are_shown_not_fatal(tmp_path):
    write_sample_like_set(tmp_path)
    config = tmp_path / "config.yaml"
    config.write_text(SYNTHETIC_CONFIG)
    assert main(["-q", "run", str(config), "--progress", "none", "--target", "wide"]) == 0
    out = tmp_path / "report"
    assert main(["-q", "report", str(config), "-o", str(out)]) == 0
    data = json.loads((out / "report.json").read_text())
    cells = [c for g in data["garments"] for c in g["cells"]]
    missing = [c for c in cells if c["problem"]]
    assert {c["target"] for c in missing} == {"tall"} and len(missing) == 2 * 3
    assert all("not refit yet" in c["problem"] and not c["tile"] for c in missing)
    assert all(c["values"] for c in cells if c["target"] == "wide")
    assert "not refit yet" in (out / "index.html").read_text()


def test_unreadable_input_is_shown_in_the_page(tmp_path):
    write_sample_like_set(tmp_path)
    config = tmp_path / "config.yaml"
    config.write_text(SYNTHETIC_CONFIG)
    assert main(["-q", "run", str(config), "--progress", "none"]) == 0
    (tmp_path / "garments" / "jacket.usda").write_text("#usda 1.0\n(\n  this is not usd\n")
    out = tmp_path / "report"
    assert main(["-q", "report", str(config), "-o", str(out)]) == 0
    cells = [c for g in json.loads((out / "report.json").read_text())["garments"] for c in g["cells"]]
    assert cells and all("jacket.usda" in c["problem"] for c in cells)  # the layer group cannot be compared
    assert "cannot read the inputs" in (out / "index.html").read_text()


def test_no_outputs_is_one_clear_error(tmp_path, capsys):
    write_sample_like_set(tmp_path)
    config = tmp_path / "config.yaml"
    config.write_text(SYNTHETIC_CONFIG)
    assert main(["-q", "report", str(config), "-o", str(tmp_path / "report")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no refit outputs" in err[0] and str(tmp_path / "out") in err[0]
    assert "Traceback" not in err[0]
    assert not (tmp_path / "report").exists()


@pytest.fixture(scope="module")
def browser():
    path = find_browser()
    if path is None:  # a failure, not a skip: the report's promise is that it works in a browser
        pytest.fail("no Chromium found: install Debian's chromium package (`.ci/run` does; "
                    "or `apt-get install chromium`)")
    return path


def test_page_loads_in_chromium_without_errors_and_every_image_shows(report, browser):
    page = load_page(report / "index.html", browser)
    assert page.console_errors == [] and page.failed_requests == []
    srcs = _srcs((report / "index.html").read_text())
    assert sorted(i["src"] for i in page.images) == sorted(srcs) and len(srcs) >= 12
    for img in page.images:
        assert img["complete"] and img["width"] > 0 and img["height"] > 0, img
    assert page.title.startswith("Refit report") and "over a quality gate" in page.text


def _pixels(png: bytes) -> np.ndarray:
    """(h, w, 3) int pixels of a screenshot below the view's button bar."""
    import io

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)[60:]


def _drawn_fraction(png: bytes) -> float:
    """Share of the view's pixels that differ from its background."""
    return float((np.abs(_pixels(png) - np.array([246, 246, 244])).sum(axis=2) > 24).mean())


def test_3d_view_loads_its_meshes_on_demand_and_draws_the_refit_and_the_source(report, browser):
    html = (report / "index.html").read_text()
    cells = json.loads((report / "report.json").read_text())["garments"]
    n_cells = sum(len(g["cells"]) for g in cells)
    view = open_view3d(report / "index.html", browser, keys=("h", "s", "b"))
    assert view.page.console_errors == [] and view.page.failed_requests == []
    assert view.buttons == n_cells == html.count('class="v3d-open"')
    assert view.scripts_before == ["3d/viewer.js"]  # no mesh is loaded with the page
    first = re.search(r'<button type="button" class="v3d-open"[^>]*>', html).group(0)
    wanted = sorted(re.findall(r'data-(?:body|refit|source|source-body)="([^"]+)"', first))
    assert sorted(view.scripts_after) == wanted  # the clicked cell's four meshes, nothing more
    assert view.states == ["drawn"] * 4
    heat, plain, source, bare = view.screenshots  # refit with its heat map, without, the source, without body
    assert _drawn_fraction(heat) > 0.05 and _drawn_fraction(source) > 0.05  # body and garment fill the view
    assert _pixels(heat).shape == _pixels(plain).shape and np.any(_pixels(heat) != _pixels(plain))  # recoloured
    assert abs(_drawn_fraction(heat) - _drawn_fraction(plain)) < 0.01  # ... the same shapes
    assert np.any(_pixels(plain) != _pixels(source))
    assert _drawn_fraction(bare) < _drawn_fraction(source) - 0.02  # without the body less is covered


def test_3d_view_says_what_is_wrong_when_a_mesh_is_missing(report, tmp_path, browser):
    broken = tmp_path / "broken"
    shutil.copytree(report, broken)
    html = (broken / "index.html").read_text()
    refit = re.search(r'data-refit="([^"]+)"', html).group(1)
    (broken / refit).unlink()
    view = open_view3d(broken / "index.html", browser)
    assert view.states == [f"error: cannot load {refit}"]


def test_browser_check_catches_a_broken_page(tmp_path, browser):
    """The harness can fail: a missing image and a script error are reported."""
    Image.fromarray(np.zeros((4, 4, 3), dtype=np.uint8)).save(tmp_path / "ok.png")
    (tmp_path / "bad.html").write_text('<!DOCTYPE html><html><head><title>t</title></head><body>'
                                       '<img src="ok.png"><img src="gone.png">'
                                       '<script>console.error("boom"); undefinedCall();</script></body></html>')
    page = load_page(tmp_path / "bad.html", browser)
    state = {i["src"]: i["width"] for i in page.images}
    assert state == {"ok.png": 4, "gone.png": 0}
    assert any("boom" in e for e in page.console_errors)
    assert any("undefinedCall" in e for e in page.console_errors)
    assert page.failed_requests  # gone.png


def test_report_offline_page_has_no_external_references(report):
    html = (report / "index.html").read_text()
    assert not re.search(r'(src|href)="(https?:)?//', html)
    assert re.findall(r"<script[^>]*>", html) == ['<script src="3d/viewer.js">']  # the 3D view, beside it
    shutil.copytree(report, report.parent / "moved_report")  # relative image paths survive a move
    moved = (report.parent / "moved_report" / "index.html").read_text()
    assert all((report.parent / "moved_report" / s).is_file() for s in _srcs(moved))
