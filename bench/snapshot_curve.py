"""Table XI success against training minutes: the learning curve issue 6 asks for, measured on
the evaluation protocol instead of the training episodes.

    python bench/snapshot_curve.py --snapshots runs/full/model_*.pt --trials 36 --out runs/curve
    python bench/snapshot_curve.py --snapshots full_snapshots.tgz ...   # from the GPU script

Each snapshot (a learner checkpoint, or the small actor-only copy that
``learn.checkpoint.actor_snapshot`` writes and ``bench/gpu_train_eval.sh`` brings back in
``<run>_snapshots.tgz``) is run on every Table XI cell with ``--trials`` trials a cell (fewer
than Table XI's 216: a curve, not the table) and the same seed, so every snapshot meets the same
trials. The training minutes come from the checkpoint's own clock (``counters.wall_time``,
cumulative over resumes). Writes ``curve.json``, ``curve.md`` and ``curve.png`` under ``--out``.
``--merge`` adds the rows of earlier ``curve.json`` files (same trials, seed, sizes and levels),
so that a run trained over several sessions gets one curve without evaluating old snapshots
again:

    python bench/snapshot_curve.py --merge s28/curve.json --snapshots s29/*.pt --out s29/curve

``--compare LABEL=curve.json ...`` draws other runs' curves (measured on the same trials) beside
this one, or alone, in ``compare.png`` (success against minutes and against iterations) and
``compare.md``:

    python bench/snapshot_curve.py --compare s40=s40/curve.json s44=s44/curve.json --out cmp
Runs on CPU or GPU (``--device``).
"""

from __future__ import annotations

import argparse
import sys
import tarfile
import tempfile
from pathlib import Path

from corridorpush.evaluation.report import write_result_files


def snapshot_files(specs: list[str], tmp: Path) -> list[Path]:
    """Checkpoint files from paths, folders (their model_*.pt) and .tgz archives (extracted to
    ``tmp``)."""
    files = []
    for spec in specs:
        p = Path(spec)
        if not p.exists():
            raise SystemExit(f"--snapshots: {p} does not exist")
        if p.is_dir():
            files += sorted(p.glob("*.pt"))
        elif p.name.endswith((".tgz", ".tar.gz")):
            dest = tmp / p.name.split(".")[0]
            with tarfile.open(p) as tf:
                tf.extractall(dest, filter="data")
            files += sorted(dest.rglob("*.pt"))
        else:
            files.append(p)
    if not files:
        raise SystemExit(f"--snapshots {specs}: no checkpoint files found")
    return files


MERGE_KEYS = ("trials_per_cell", "sizes", "levels", "seed")
"""What an earlier curve must share with this one to be merged into it (the device may differ:
the evaluation is the same on CPU and GPU up to float rounding)."""


def merged_rows(paths: list[str], meta: dict, option: str = "--merge") -> list[dict]:
    """The rows of earlier ``curve.json`` files; SystemExit naming ``option`` where a file is
    missing, is not a curve, or was measured on other trials than ``meta`` describes."""
    import json
    rows = []
    for spec in paths:
        p = Path(spec)
        if not p.is_file():
            raise SystemExit(f"{option}: {p} does not exist")
        try:
            d = json.loads(p.read_text())
            old, new_rows = d["meta"], list(d["rows"])
        except (ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"{option}: {p} is not a curve.json of this script ({e})") from None
        for key in MERGE_KEYS:
            a, b = old.get(key), meta[key]
            if (list(a) if isinstance(a, (list, tuple)) else a) != b:
                raise SystemExit(f"{option}: {p} has {key} = {a}, this curve {b}: the rows "
                                 "would not be measured on the same trials")
        rows += new_rows
    return rows


def compared_curves(specs: list[str], meta: dict) -> list[tuple[str, list[dict]]]:
    """``LABEL=curve.json`` specs as (label, rows by iteration); each curve must be measured on
    the trials ``meta`` describes (SystemExit naming ``--compare`` otherwise)."""
    out = []
    for spec in specs:
        label, sep, path = spec.partition("=")
        if not sep or not label or not path:
            raise SystemExit(f"--compare {spec!r}: give LABEL=path/to/curve.json")
        if label in (lb for lb, _ in out):
            raise SystemExit(f"--compare: label {label!r} given twice")
        rows = merged_rows([path], meta, "--compare")
        out.append((label, sorted(rows, key=lambda r: r["iteration"])))
    return out


def plot_compare(curves: list[tuple[str, list[dict]]], trials: int, out: Path) -> None:
    """``compare.png``: Table XI success of each curve against its run's training minutes
    (left) and iterations (right); ``compare.md``: the rows side by side, one block a curve."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_t, ax_i) = plt.subplots(1, 2, figsize=(10.0, 3.8), sharey=True)
    for label, rows in curves:
        y = [r["success_rate"] for r in rows]
        ax_t.plot([r["minutes"] for r in rows], y, marker="o", label=label)
        ax_i.plot([r["iteration"] for r in rows], y, marker="o", label=label)
    ax_t.set_xlabel("training time [min], each run's clock")
    ax_i.set_xlabel("iteration")
    ax_t.set_ylabel(f"Table XI success [%] ({trials} trials a cell)")
    for ax in (ax_t, ax_i):
        ax.grid(alpha=0.3)
    ax_t.legend()
    fig.tight_layout()
    fig.savefig(out / "compare.png", dpi=120)
    plt.close(fig)
    lines = [f"Table XI success [%], {trials} trials a cell, against each run's training minutes", ""]
    for label, rows in curves:
        lines += [f"**{label}**", "", "| iteration | training [min] | success [%] | arrival [%] |",
                  "|---:|---:|---:|---:|"]
        lines += [f"| {r['iteration']} | {r['minutes']:.1f} | {r['success_rate']:.1f} | "
                  f"{r['arrival_rate']:.1f} |" for r in rows]
        lines.append("")
    (out / "compare.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--snapshots", nargs="+", default=[],
                   help="checkpoint files, run folders or <run>_snapshots.tgz")
    p.add_argument("--merge", nargs="+", default=[],
                   help="curve.json files of earlier runs of this script to add to the curve")
    p.add_argument("--compare", nargs="+", default=[], metavar="LABEL=CURVE_JSON",
                   help="curve.json files of other runs (same trials) drawn beside this one in\n"
                        "compare.png (success against minutes and iterations) and compare.md")
    p.add_argument("--label", default="this run",
                   help="this curve's name in compare.png (with --snapshots or --merge)")
    p.add_argument("--trials", type=int, default=36, help="trials per Table XI cell")
    p.add_argument("--sizes", type=float, nargs="+", default=[0.3, 0.4, 0.5])
    p.add_argument("--levels", type=int, nargs="+", default=[1, 2], choices=[1, 2])
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-s", type=float, default=None,
                   help="episode length [s] (default: the config's, 20 s)")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if not 1 <= args.trials <= 10000:
        raise SystemExit(f"--trials {args.trials}: allowed range [1, 10000]")
    if not args.snapshots and not args.merge and not args.compare:
        raise SystemExit("--snapshots, --merge or --compare: give at least one")
    meta = {"trials_per_cell": args.trials, "sizes": args.sizes, "levels": args.levels,
            "seed": args.seed, "device": args.device}
    merged = merged_rows(args.merge, meta)
    others = compared_curves(args.compare, meta)
    if args.label in (lb for lb, _ in others):
        raise SystemExit(f"--label {args.label!r} is also a --compare label")
    out = Path(args.out)
    if not args.snapshots and not args.merge:       # a comparison of finished curves alone
        out.mkdir(parents=True, exist_ok=True)
        plot_compare(others, args.trials, out)
        return 0
    import numpy as np
    import torch
    from corridorpush.env import quiet_warp
    quiet_warp()
    from corridorpush.evaluation import harness, metrics

    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for f in snapshot_files(args.snapshots, Path(tmp)) if args.snapshots else []:
            ck = torch.load(f, map_location="cpu", weights_only=False)
            policy = harness.checkpoint_policy(f, args.device)
            cfg = harness.checkpoint_eval_config(f)   # pushes and forces off, as `evaluate`
            r = harness.evaluate(policy, cfg, sizes=tuple(args.sizes), levels=tuple(args.levels),
                                 trials=args.trials, device=args.device, seed=args.seed,
                                 episode_s=args.episode_s)
            lv = np.asarray(r.trials.level)
            row = {"snapshot": f.name, "iteration": int(ck["iteration"]),
                   "minutes": float((ck.get("counters") or {}).get("wall_time", float("nan"))) / 60,
                   "env_steps": int((ck.get("counters") or {}).get("env_steps", 0)),
                   **{k: v for k, v in metrics.summarize(r.outcomes).items()
                      if k in ("n", "arrival_rate", "success_rate", "fall_rate", "time_mean")}}
            for level in args.levels:
                s = metrics.summarize(r.outcomes, mask=lv == level)
                row[f"success_level{level}"] = s["success_rate"]
            rows.append(row)
            print(f"{f.name}: iteration {row['iteration']}, {row['minutes']:.1f} min: success "
                  f"{row['success_rate']:.1f} %, arrival {row['arrival_rate']:.1f} %, falls "
                  f"{row['fall_rate']:.1f} % ({row['n']} trials)", file=sys.stderr, flush=True)
    rows = sorted(rows + merged, key=lambda r: r["iteration"])
    lines = [f"Table XI cells {args.sizes} x levels {args.levels}, {args.trials} trials a cell, "
             f"seed {args.seed}, device {args.device}\n",
             "| iteration | training [min] | success [%] | " +
             " | ".join(f"success L{lv} [%]" for lv in args.levels) +
             " | arrival [%] | falls [%] |", "|---:|---:|---:|" + "---:|" * len(args.levels)
             + "---:|---:|"]
    for r in rows:
        lines.append(f"| {r['iteration']} | {r['minutes']:.1f} | {r['success_rate']:.1f} | " +
                     " | ".join(f"{r[f'success_level{lv}']:.1f}" for lv in args.levels) +
                     f" | {r['arrival_rate']:.1f} | {r['fall_rate']:.1f} |")
    write_result_files(out, "curve", {"meta": meta, "rows": rows}, lines)
    print("\n".join(lines))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    t = [r["minutes"] for r in rows]
    for key, label in (("success_rate", "success"), ("arrival_rate", "arrival"),
                       ("fall_rate", "falls")):
        ax.plot(t, [r[key] for r in rows], marker="o", label=label)
    ax.set_xlabel("training time [min]")
    ax.set_ylabel(f"Table XI trials [%] ({args.trials} a cell)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=120)
    plt.close(fig)
    if others:
        plot_compare([(args.label, rows), *others], args.trials, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
