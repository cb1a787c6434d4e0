"""Start-up cost: the package and the CLI's help import no engine, USD or array library."""

import subprocess
import sys

HEAVY = ("numpy", "scipy", "pxr", "lagrange", "embreex", "cvxopt")


def _loaded_after(code: str) -> set[str]:
    probe = f"{code}\nimport sys\nprint('LOADED:', *[m for m in {HEAVY!r} if m in sys.modules], file=sys.stderr)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return set(out.stderr.strip().splitlines()[-1].split()[1:])


def test_importing_the_package_loads_no_engine():
    assert _loaded_after("import refit_pipeline") == set()


def test_engine_names_load_on_first_use():
    assert {"numpy", "scipy"} <= _loaded_after("from refit_pipeline import refit, Mesh")


def test_cli_help_loads_no_engine():
    code = ("from refit_pipeline.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert _loaded_after(code) == set()


def test_one_off_refit_path_loads_no_config_schema():
    probe = "import refit_pipeline.pipeline.execute, sys\nprint('LOADED:', 'pydantic' in sys.modules, file=sys.stderr)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stderr.strip().splitlines()[-1] == "LOADED: False"


def test_a_refit_with_its_post_pass_loads_no_scipy_linalg():
    """scipy.sparse.csgraph and scipy.linalg cost ~0.12 s at every CLI start; a single garment's refit needs neither."""
    code = "\n".join([
        "import sys; sys.path.insert(0, 'tests')",
        "from geometry_fixtures import band_garment, body_sphere",
        "from refit_pipeline import GarmentRefitter",
        "body = body_sphere(32, 16)",
        "target = body.with_points(body.points * [1.1, 1.0, 0.95])",
        "refitter = GarmentRefitter(band_garment(gap=0.03, n_around=60, n_down=14), body)",
        "points = refitter.refit(target).points",
        "_, report = refitter.settle(points * 0.9, target)",  # pushed inside: the post-pass pins and solves
        "assert report.inside_before > 10 and report.inside_after < report.inside_before, report",
        "print('LOADED:', *[m for m in ('scipy.linalg', 'scipy.sparse.csgraph', 'scipy.sparse.linalg')"
        " if m in sys.modules], file=sys.stderr)",
    ])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stderr.strip().splitlines()[-1] == "LOADED:"
