"""How far a policy's Table XI result comes from the training tasks: one Table XI cell, run as
the paper draws it and with the trial generator moved one step at a time toward the training
tasks (same seed, same random draws):

    python bench/protocol_probe.py --checkpoint runs/full --size 0.4 --level 1 --trials 32

* ``paper``: goal in any direction from the box, C0 randomly oriented (section IV-A.2);
* ``goal``: the goal within ``--goal-bearing`` (default pi / 2, the training tasks of sessions
  1-3) of the robot->box line;
* ``axis``: C0 turned onto the box->goal line (section III-B's training corridors);
* ``goal+axis``: both.

Prints arrival, success, first-arrival time, time outside the corridor and falls per variant and
writes ``probe.json`` / ``probe.md`` under ``--out``. Runs on CPU or GPU (``--device``) with
Table XI's config (the checkpoint's, pushes and disturbance forces off, mixed terrain;
``--override`` changes any field, e.g. ``obs.corridor_order=given``). Before session 4's fix it
ran with the checkpoint's training config, pushes and forces on.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from corridorpush.evaluation.report import write_result_files

VARIANTS = {"paper": {}, "goal": {"goal_bearing": None}, "axis": {"corridor_axis": "push"},
            "goal+axis": {"goal_bearing": None, "corridor_axis": "push"}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="model_*.pt or run folder (default: the "
                   "shipped policy)")
    p.add_argument("--size", type=float, default=0.4)
    p.add_argument("--level", type=int, default=1, choices=[1, 2])
    p.add_argument("--trials", type=int, default=32)
    p.add_argument("--goal-bearing", type=float, default=math.pi / 2)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-s", type=float, default=None, help="episode length [s] (default: "
                   "the config's, 20 s)")
    p.add_argument("--override", nargs="*", default=[], metavar="KEY=VALUE",
                   help="SimConfig overrides, e.g. obs.corridor_order=given")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if not (0.0 < args.goal_bearing <= math.pi):
        raise SystemExit(f"--goal-bearing {args.goal_bearing}: allowed range (0, pi]")
    import warp as wp
    wp.config.quiet = True
    from corridorpush.config import apply_overrides
    from corridorpush.evaluation import harness
    from corridorpush.learn.checkpoint import pretrained_path

    ck = args.checkpoint or str(pretrained_path("full"))
    policy = harness.checkpoint_policy(ck, args.device)
    cfg = harness.checkpoint_eval_config(ck)   # pushes and forces off, as `evaluate` runs it
    apply_overrides(cfg, args.override)
    rows = []
    for name in args.variants:
        kw = {k: (args.goal_bearing if v is None else v) for k, v in VARIANTS[name].items()}
        r = harness.evaluate(policy, cfg, sizes=(args.size,), levels=(args.level,),
                             trials=args.trials, device=args.device, seed=args.seed,
                             protocol_kw=kw, episode_s=args.episode_s)
        c = r.cells[0]
        rows.append({"variant": name, "protocol": kw, **{k: c[k] for k in (
            "arrival_rate", "success_rate", "time_mean", "violation_time_mean", "fall_rate")}})
        print(json.dumps(rows[-1]), flush=True)
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    lines = [f"Table XI cell Size {args.size}, Level {args.level}, {args.trials} trials, seed "
             f"{args.seed}, {args.device}, checkpoint {ck}", "",
             "| trials | arrival [%] | success [%] | first arrival [s] | outside [s] | falls [%] |",
             "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['variant']} | {fmt(r['arrival_rate'])} | {fmt(r['success_rate'])} | "
              f"{fmt(r['time_mean'])} | {r['violation_time_mean']:.2f} | {fmt(r['fall_rate'])} |"
              for r in rows]
    print("\n".join(lines))
    write_result_files(args.out, "probe", rows, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
