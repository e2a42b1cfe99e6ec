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


def merged_rows(paths: list[str], meta: dict) -> list[dict]:
    """The rows of earlier ``curve.json`` files; SystemExit naming ``--merge`` where a file is
    missing, is not a curve, or was measured on other trials than ``meta`` describes."""
    import json
    rows = []
    for spec in paths:
        p = Path(spec)
        if not p.is_file():
            raise SystemExit(f"--merge: {p} does not exist")
        try:
            d = json.loads(p.read_text())
            old, new_rows = d["meta"], list(d["rows"])
        except (ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"--merge: {p} is not a curve.json of this script ({e})") from None
        for key in MERGE_KEYS:
            a, b = old.get(key), meta[key]
            if (list(a) if isinstance(a, (list, tuple)) else a) != b:
                raise SystemExit(f"--merge: {p} has {key} = {a}, this curve {b}: the rows "
                                 "would not be measured on the same trials")
        rows += new_rows
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--snapshots", nargs="+", default=[],
                   help="checkpoint files, run folders or <run>_snapshots.tgz")
    p.add_argument("--merge", nargs="+", default=[],
                   help="curve.json files of earlier runs of this script to add to the curve")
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
    if not args.snapshots and not args.merge:
        raise SystemExit("--snapshots or --merge: give at least one")
    meta = {"trials_per_cell": args.trials, "sizes": args.sizes, "levels": args.levels,
            "seed": args.seed, "device": args.device}
    merged = merged_rows(args.merge, meta)
    import numpy as np
    import torch
    from corridorpush.env import quiet_warp
    quiet_warp()
    from corridorpush.evaluation import harness, metrics

    out = Path(args.out)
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
