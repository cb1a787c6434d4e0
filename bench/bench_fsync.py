"""Cost of durable writes: atomic writes of task-file-sized files with and without fsync.

    .venv/bin/python bench/bench_fsync.py [FOLDER]   # default: a temporary folder under out/

Writes 40 files of 1 MB (a sample task file is 0.3-1.3 MB) and 40 small ones (a manifest)
through files.write_text_atomic, once with REFIT_PIPELINE_FSYNC unset and once with =0,
and prints the mean time per write. The figure depends on the disk (and, on a shared
machine, on the other sessions' I/O).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_pipeline.files import FSYNC_ENV, write_text_atomic  # noqa: E402


def bench(folder: Path, size: int, n: int = 40) -> float:
    text = "x" * size
    t0 = time.perf_counter()
    for i in range(n):
        write_text_atomic(folder / f"f{i % 4}.txt", text)
    return (time.perf_counter() - t0) / n


def main() -> None:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out")
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        for label, value in (("fsync on", None), ("fsync off", "0")):
            if value is None:
                os.environ.pop(FSYNC_ENV, None)
            else:
                os.environ[FSYNC_ENV] = value
            big = bench(Path(tmp), 1 << 20)
            small = bench(Path(tmp), 200)
            print(f"{label:9s}: 1 MB write {big * 1e3:7.2f} ms, 200 B write {small * 1e3:6.2f} ms")


if __name__ == "__main__":
    main()
