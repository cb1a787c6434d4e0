"""Durable writes (issue #17, item 4): the file's data is fsynced before its rename into
place and the folder after it, for plain files and USD layers alike; REFIT_PIPELINE_FSYNC=0
turns both off. Checked on the real system calls (strace), not on a stand-in."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
# strace watches the system calls; `make test` installs it (a missing strace fails, never skips)

SCRIPT = """
import sys
from pxr import Sdf
from refit_pipeline.files import write_text_atomic
from refit_pipeline.usd.layers import export_atomic
write_text_atomic(sys.argv[1] + "/new/manifest.json", "{}\\n")
layer = Sdf.Layer.CreateAnonymous(".usda")
Sdf.CreatePrimInLayer(layer, "/Garment")
export_atomic(layer, sys.argv[1] + "/new/garments/shirt.usdc")
"""


def _trace(tmp_path: Path, env_extra: dict) -> list[tuple[str, str]]:
    """[(call, path)] of this run's openat/fsync/rename calls under ``tmp_path``, fds resolved."""
    log = tmp_path / "strace.log"
    env = dict(os.environ, PYTHONPATH=str(REPO), **env_extra)
    subprocess.run(["strace", "-f", "-o", str(log), "-e", "trace=openat,fsync,fdatasync,rename,renameat,renameat2,close",
                    sys.executable, "-c", SCRIPT, str(tmp_path)], check=True, env=env, capture_output=True)
    fds: dict[tuple[str, str], str] = {}
    calls = []
    for line in log.read_text().splitlines():
        pid, _, rest = line.partition(" ")
        rest = rest.strip()
        m = re.match(r'openat\(AT_FDCWD, "([^"]+)".*= (\d+)$', rest)
        if m:
            fds[(pid, m.group(2))] = m.group(1)
            continue
        m = re.match(r"f(?:data)?sync\((\d+)\)\s+= 0", rest)
        if m and (pid, m.group(1)) in fds:
            calls.append(("fsync", fds[(pid, m.group(1))]))
            continue
        m = re.match(r'rename(?:at2?)?\((?:AT_FDCWD, )?"([^"]+)", (?:AT_FDCWD, )?"([^"]+)"', rest)
        if m:
            calls.append(("rename", m.group(2)))
    return [(c, p) for c, p in calls if p.startswith(str(tmp_path))]


def test_files_and_folders_are_fsynced_around_the_rename(tmp_path):
    calls = _trace(tmp_path, {})
    for final in (tmp_path / "new/manifest.json", tmp_path / "new/garments/shirt.usdc"):
        i = calls.index(("rename", str(final)))
        # the temporary's data before the rename (it is the same file under its temporary name)
        assert any(c == "fsync" and Path(p).parent == final.parent and ".tmp" in Path(p).name
                   for c, p in calls[:i]), calls
        # the folder after it, so the new name itself survives a power loss
        assert ("fsync", str(final.parent)) in calls[i + 1:], calls
    # the folders the run created are recorded in their parents
    assert ("fsync", str(tmp_path)) in calls and ("fsync", str(tmp_path / "new")) in calls


def test_scratch_runs_can_turn_fsync_off(tmp_path):
    calls = _trace(tmp_path, {"REFIT_PIPELINE_FSYNC": "0"})
    assert ("rename", str(tmp_path / "new/garments/shirt.usdc")) in calls
    assert not [c for c in calls if c[0] == "fsync"], calls
