"""The normal tightness κ (RefitOptions.normal_tightness): gap against layout, per garment.

Tabulates and plots full-method runs of ``bench/bench_sample_refits.py`` made at several κ
(the runs are the measurement; this script only reads their JSON), next to a run with the
weights from before issue #14 if one is given.

Usage::

    python bench/bench_sample_refits.py --modes full --set normal_tightness=16 --json k16.json
    python bench/bench_normal_tightness.py --run 1=k1.json --run 16=k16.json [--before old.md]
        [--markdown out.md] [--plot docs/bench_normal_tightness.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from _report import finite_mean

COLUMNS = [  # (key in a bench_sample_refits row, header, format)
    ("converged", "converged", None),
    ("rounds", "rounds", "{:.1f}"),
    ("nonaffine_mean", "non-affine", "{:.4f}"),
    ("bend_mean", "bending °", "{:.2f}"),
    ("spikes", "spikes", "{:.1f}"),
    ("gap_err_mean", "gap err cm mean", "{:.3f}"),
    ("gap_err_p95", "gap err cm p95", "{:.3f}"),
    ("new_inside_pct", "new inside %", "{:.2f}"),
    ("layer_violation_pct", "layer viol. %", "{:.2f}"),
    ("refit_s", "refit s", "{:.2f}"),
]


def summarise(rows: list[dict], mode: str = "full") -> dict[str, dict[str, float]]:
    """Per garment: the mean of every column over the runs of ``mode``."""
    out: dict[str, dict[str, float]] = {}
    for g in dict.fromkeys(r["garment"] for r in rows):
        sel = [r for r in rows if r["garment"] == g and r["mode"] == mode]
        if not sel:
            continue
        s = {"n": len(sel), "converged": sum(bool(r["converged"]) for r in sel)}
        for key, _, _ in COLUMNS[1:]:
            s[key] = finite_mean(np.nan if r.get(key) is None else r[key] for r in sel)
        out[g] = s
    return out


def table(runs: dict[float, dict]) -> str:
    lines = ["| garment | κ | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
             "| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |"]
    garments = list(dict.fromkeys(g for s in runs.values() for g in s))
    for g in garments:
        for kappa, s in runs.items():
            if g not in s:
                continue
            row = s[g]
            cells = [f"{row['converged']}/{row['n']}"]
            for key, _, fmt in COLUMNS[1:]:
                cells.append("–" if not np.isfinite(row[key]) else fmt.format(row[key]))
            lines.append(f"| {g} | {kappa:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(runs: dict[float, dict], path: str, before: dict[str, dict] | None = None) -> None:
    from _report import pyplot  # noqa: PLC0415

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    garments = list(dict.fromkeys(g for s in runs.values() for g in s))
    colours = dict(zip(garments, ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]))
    for ax, key, label in ((axes[0], "nonaffine_mean", "non-affine distortion (mean)"),
                           (axes[1], "bend_mean", "bending ° (mean)")):
        for g in garments:
            ks = [k for k in runs if g in runs[k]]
            xs = [runs[k][g]["gap_err_mean"] * 10 for k in ks]
            ys = [runs[k][g][key] for k in ks]
            ax.plot(xs, ys, "o-", color=colours[g], label=g)
            for k, x, y in zip(ks, xs, ys):
                ax.annotate(f"κ={k:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
            if before and g in before:
                ax.plot([before[g]["gap_err_mean"] * 10], [before[g][key]], "x", color=colours[g], ms=9,
                        label=f"{g}, before #14")
        ax.set_xlabel("gap error, mm (mean)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Normal tightness: gap kept against layout smoothed (sample refits, full method)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def read_markdown_before(path: str) -> dict[str, dict]:
    """Full-method rows of a bench_sample_refits markdown table (an older run without JSON)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 13 or cells[1] != "full":
            continue
        first = lambda c: float(c.split("/")[0])  # noqa: E731
        out[cells[0]] = {"nonaffine_mean": first(cells[6]), "bend_mean": first(cells[7]),
                         "gap_err_mean": first(cells[11])}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", action="append", required=True, metavar="KAPPA=JSON",
                    help="a bench_sample_refits JSON made with normal_tightness=KAPPA")
    ap.add_argument("--before", default=None, help="markdown table of a run before issue #14 (marked x)")
    ap.add_argument("--markdown", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    runs = {}
    for spec in args.run:
        kappa, path = spec.split("=", 1)
        runs[float(kappa)] = summarise(json.loads(Path(path).read_text())["rows"])
    runs = dict(sorted(runs.items()))
    text = table(runs)
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")
    if args.plot:
        plot(runs, args.plot, read_markdown_before(args.before) if args.before else None)


if __name__ == "__main__":
    main()
