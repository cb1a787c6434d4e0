"""Cost of the stage pre-flight (crash isolation of `run`) on a config's inputs.

    .venv/bin/python bench/bench_preflight.py [configs/sample.yaml]

Times, in this fresh process: (a) the pre-flight, one worker process that opens, composes
and reads every value of every input stage (what `run` now pays once per command), and
(b) what the plan used to do instead, opening each stage here to list its layers.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> None:
    config = sys.argv[1] if len(sys.argv) > 1 else str(REPO / "configs/sample.yaml")
    from refit_pipeline.pipeline import preflight
    from refit_pipeline.pipeline.config import load_config

    cfg = load_config(config)
    stages = sorted({str(cfg.resolve(g.stage)) for g in cfg.model.garments.values()}
                    | {str(cfg.resolve(c.stage)) for c in cfg.model.characters.values()})
    t0 = time.perf_counter()
    res = preflight.check_stages(stages)
    t1 = time.perf_counter()
    from refit_pipeline.usd.stage import open_stage

    t2 = time.perf_counter()
    for s in stages:
        stage = open_stage(s)
        sorted({layer.realPath for layer in stage.GetUsedLayers() if layer.realPath})
    t3 = time.perf_counter()
    ok = sum("layers" in r for r in res.values())
    print(f"{len(stages)} stages ({ok} readable): pre-flight {t1 - t0:.2f} s (one process); "
          f"in-process open for the layer lists {t3 - t2:.2f} s")


if __name__ == "__main__":
    main()
