"""The shipped Full lineage's learning curve: Table XI success against training minutes.

Every Full policy shipped since session 28 was evaluated on the same 1 296 Table XI trials (216 a
cell, seed 0, CPU) and its evaluation saved in ``docs/sample_eval/results_s<N>.json.gz``. This
script reads those files and plots success and arrival against the lineage's training clock
(``train_wall_s`` of ``corridorpush/policies/full.json`` when each was shipped: one run's wall
clock; from iteration 3800 on the run shared its GPU with one or two others, so the GPU time
spent is two to three times the clock's growth there), and writes the Markdown table of
docs/results.md:

    python bench/lineage_curve.py --out docs/sample_eval/lineage_s39.png

Up to session 36 the trials are those of the protocol of sessions 28-36, in which 23 of the 1 296
could be won by no policy (a box starting at its local goal; docs/evaluation.md); from session 37
on they hand over with the robot inside. The same robot, box and goal either way: session 36's
policy is in the table under both (rows "36" and "36 (37's protocol)").

The clock of the policy shipped now is read from ``full.json``; the older ones are the values
their ``full.json`` held when they were shipped (``LINEAGE`` below; docs/results.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from corridorpush.evaluation.report import _same_trials, load_results

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "docs" / "sample_eval"

# (sessions it was shipped in, what it is, lineage clock [min] or None: full.json's now,
#  saved evaluation, model name in it)
LINEAGE = [
    ("28", "1594", 22.4, "results_s28.json.gz", "full_scratch"),
    ("29-31", "3800", 36.7, "results_s29.json.gz", "full"),
    ("32-33", "average, 4300-4900", 52.3, "results_s32.json.gz", "full"),
    ("34", "average, 5400-6550", 75.2, "results_s34.json.gz", "full"),
    ("35", "average, 7050-8107", 97.4, "results_s35.json.gz", "full"),
    ("36", "average, 8600-9714", 119.8, "results_s36.json.gz", "full"),
    ("36 (37's protocol)", "average, 8600-9714", 119.8, "results_s37.json.gz", "ship36"),
    ("37-38", "average of 36's and 10150-10700", 134.1, "results_s37.json.gz", "full"),
    ("39", "average of 37's and hold 11300-12750", None, "results_s39.json.gz", "full"),
]


def _load(path: Path, model: str):
    """One model of a saved evaluation (``report.load_results``' namespace)."""
    models = load_results(path)
    if model not in models:
        raise ValueError(f"{path.name}: no model {model!r} (has {sorted(models)})")
    return models[model]


def _level_success(cells: list[dict], level: int) -> float:
    """Success [%] over the cells of one level, weighted by their trial counts."""
    cs = [c for c in cells if c["level"] == level]
    n = sum(c["n"] for c in cs)
    return sum(c["n"] * c["success_rate"] for c in cs) / n if n else float("nan")


def row(res) -> dict:
    """Success, arrival, per-level success [%] and mean first arrival [s] of one evaluation
    (``outcomes`` and ``cells`` as ``report.load_results`` gives them)."""
    out = res.outcomes
    arrived = np.asarray(out.arrived, bool)
    n = len(arrived)
    return {"n": n, "success": 100.0 * int(np.sum(out.success)) / n,
            "arrival": 100.0 * int(arrived.sum()) / n,
            "l1": _level_success(res.cells, 1), "l2": _level_success(res.cells, 2),
            "first": (float(np.mean(np.asarray(out.first_arrival_time)[arrived]))
                      if arrived.any() else float("nan"))}


def lineage_rows(sample: Path = SAMPLE) -> list[dict]:
    now = json.loads((ROOT / "corridorpush" / "policies" / "full.json").read_text())
    rows, first = [], None
    for session, what, minutes, name, model in LINEAGE:
        res = _load(sample / name, model)
        if first is not None and not _same_trials(first, res):
            raise ValueError(f"{name}: not the trials of {LINEAGE[0][3]} (robot, box, goal)")
        first = res if first is None else first
        rows.append(dict(row(res), session=session, what=what,
                         minutes=minutes if minutes is not None else now["train_wall_s"] / 60))
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| shipped in session | iteration | minutes | success % | arrival % | "
             "L1 / L2 success % | first arrival [s] |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['session']} | {r['what']} | {r['minutes']:.1f} | {r['success']:.1f} "
                     f"| {r['arrival']:.1f} | {r['l1']:.1f} / {r['l2']:.1f} | {r['first']:.2f} |")
    return "\n".join(lines)


def plot(rows: list[dict], out: Path, paper_mean: float = 84.6) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = [r["minutes"] for r in rows]
    ax.plot(x, [r["success"] for r in rows], "o-", label="success (six cells)")
    ax.plot(x, [r["arrival"] for r in rows], "s--", label="arrival")
    ax.plot(x, [r["l2"] for r in rows], "^:", label="Level 2 success")
    ax.axhline(paper_mean, color="grey", lw=1, ls="-.", label=f"paper's Full ({paper_mean} %)")
    ax.axvline(30, color="red", lw=1, ls=":", label="issue 6's 30 minutes")
    for r in rows:
        ax.annotate(r["session"], (r["minutes"], r["success"]), textcoords="offset points",
                    xytext=(0, -14), ha="center", fontsize=8)
    ax.set_xlabel("lineage training clock [min] (one GPU, shared three ways from iteration 3800)")
    ax.set_ylabel("% of 1 296 Table XI trials (seed 0)")
    ax.set_title("Shipped Full policies: Table XI against training time")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], allow_abbrev=False)
    p.add_argument("--out", type=Path, default=SAMPLE / "lineage_s39.png", help="PNG to write")
    p.add_argument("--sample", type=Path, default=SAMPLE,
                   help="folder of the saved evaluations (results_s<N>.json.gz)")
    args = p.parse_args(argv)
    rows = lineage_rows(args.sample)
    print(markdown(rows))
    plot(rows, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
