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
