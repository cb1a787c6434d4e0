"""Error kinds carry their exit codes, through worker processes and Dask workers (issue #17, item 6)."""

from __future__ import annotations

import pickle

import pytest

from bad_inputs.cases import garment_damaged_compressed_data, make_project
from refit_pipeline.errors import (ConfigError, ConnectivityMismatchError, Failure, InputError, OutputError,
                                   RefitError, TopologyError, exit_code_of)
from refit_pipeline.pipeline.runner import RunSummary
from test_bad_inputs import run_cli


class _StudioInputError(InputError):
    """A subclass nobody listed anywhere: its exit code still comes from InputError."""


@pytest.mark.parametrize("exc, code", [
    (InputError("x"), 3), (TopologyError("x"), 3), (ConnectivityMismatchError("x"), 3), (_StudioInputError("x"), 3),
    (ConfigError("x"), 2), (OutputError("x"), 4), (RefitError("x"), 4), (RuntimeError("x"), 4), (ValueError("x"), 4),
])
def test_failure_keeps_kind_message_and_exit_code_through_pickling(exc, code):
    f = Failure.of(exc, "one line")
    assert exit_code_of(exc) == code
    back = pickle.loads(pickle.dumps(f))
    assert isinstance(back, Failure) and back.exit_code == code
    assert (back.kind, back.message) == (type(exc).__name__, "one line") and back == f
    assert isinstance(back.error(), {3: InputError, 2: ConfigError}.get(code, RefitError))


def test_run_exit_code_comes_from_the_errors():
    s = RunSummary()
    assert s.exit_code == 0
    s.failed["a"] = Failure.of(_StudioInputError("bad body"))
    s.failed["b"] = Failure.of(TopologyError("bad mesh"))
    assert s.exit_code == 3
    s.failed["c"] = Failure.of(OutputError("disk full"))
    assert s.exit_code == 4


@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_damaged_usdc_is_a_bad_asset_in_workers(tmp_path, executor):
    # issue #17: TfFastCompression errors surface at Get() in the worker; they name the file, exit 3
    p = make_project(tmp_path)
    garment_damaged_compressed_data(p)
    if executor == "processes":  # three frames in two chunks: two jobs in a spawn process pool
        res = run_cli(p.argv + ["--workers", "2"])
    else:
        pytest.importorskip("distributed")
        from refit_pipeline.pipeline.executors.dask import loopback_cluster

        with loopback_cluster(n_workers=1) as address:
            res = run_cli(p.argv + ["--executor", "dask", "--scheduler", address])
    lines = [line for line in res.stderr.splitlines() if line.startswith("error: ")]
    assert res.returncode == 3, res.stderr
    assert lines and all("garments/shirt.usdc: cannot read USD data (damaged file?)" in line for line in lines)
    assert "Traceback" not in res.stderr
