"""Where a policy leaves its corridors: at a hand-off, or for real.

A trial's success needs robot base and box centre inside the *active* corridor at every step
(docs/evaluation.md). When the box reaches a local goal the next corridor of the chain becomes
active at once, while the robot still stands behind the box: if the next corridor leaves less room
behind its start than that, the robot is outside the active corridor for a few steps although it
is still inside the one it just left (an obstacle-free rectangle too). This probe classes every
step outside the active corridor of each trial as

* ``handoff``: robot and box each inside the active corridor or the one before it in the chain;
* ``exit``: either of them outside both (or a done step outside, whose state is the next
  episode's),

for Table XI (``--trials`` a cell, the ``evaluate`` protocol and seed) and for missions
(``--missions``, ``--repeats`` envs each). For Table XI it also counts each trial's first exit
by phase (before the push, pushing, after arrival), by what is outside (robot, box, both) and by
the active corridor (``first_exits``). It writes ``handoff.json`` and ``handoff.md``:

    python bench/handoff_probe.py --checkpoint corridorpush/policies/full.pt --trials 36 \\
        --missions corner dogleg --out runs/handoff

The scoring itself is unchanged: a hand-off step still counts as outside.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def classify_outside(traj, corridors) -> np.ndarray:
    """(N, 3) int counts per env: steps outside the active corridor (as
    :func:`corridorpush.evaluation.metrics.score` counts them), of them hand-off steps, exit
    steps. ``traj``: a :class:`~corridorpush.evaluation.metrics.Trajectories` (or any object with
    its ``robot_inside``, ``box_inside``, ``robot_cost_out``, ``box_cost_out``, ``done``,
    ``seq_index`` (T, N) and ``base_xy``, ``box_xy`` (T, N, 2) [m]); ``corridors`` (N, K, 4, 2)
    each env's chain (CCW vertices)."""
    from corridorpush.evaluation.metrics import step_masks
    _, state_ok, outside = step_masks(traj)
    C = _chain(corridors, outside.shape[1])
    handoff = _handoff_mask(traj, C, state_ok, outside)
    return np.stack([outside.sum(axis=0), handoff.sum(axis=0),
                     (outside & ~handoff).sum(axis=0)], axis=1).astype(np.int64)


PHASES = ("before the push", "pushing", "after arrival")
"""A first exit's phase: the box still within ``moved_m`` of its start, the box moved but not yet
at the goal, the box at the goal at least once before."""


def first_exits(traj, corridors, first_arrival_time, moved_m: float = 0.1) -> list[dict | None]:
    """Each trial's first exit step (None where it has none): ``step``, ``body`` (``robot``,
    ``box`` or ``both``: which of them is outside the active corridor and the one before it;
    on a done step, whose cost is outside), ``corridor`` (the active one's index in the chain)
    and ``phase`` (:data:`PHASES`; more than ``moved_m`` [m] of box travel from its start, at
    the step or, on a done step, the one before, is a push). ``first_arrival_time`` (N,) [s],
    NaN where not arrived (``Outcomes``)."""
    from corridorpush.evaluation.metrics import step_masks
    if not 0.0 < moved_m <= 1.0:
        raise ValueError(f"moved_m = {moved_m} is outside the allowed range (0, 1] m")
    _, state_ok, outside = step_masks(traj)
    n = outside.shape[1]
    C = _chain(corridors, n)
    robot_prev, box_prev = _in_previous(traj, C)
    exit_steps = outside & ~_handoff_mask(traj, C, state_ok, outside, (robot_prev, box_prev))
    arrival = np.asarray(first_arrival_time, dtype=np.float64)
    out: list[dict | None] = []
    for e in range(n):
        ts = np.flatnonzero(exit_steps[:, e])
        if ts.size == 0:
            out.append(None)
            continue
        t = int(ts[0])
        k = int(traj.seq_index[t, e])
        if state_ok[t, e]:
            robot_out = not (traj.robot_inside[t, e] or robot_prev[t, e])
            box_out = not (traj.box_inside[t, e] or box_prev[t, e])
        else:
            robot_out, box_out = bool(traj.robot_cost_out[t, e]), bool(traj.box_cost_out[t, e])
        s = t if state_ok[t, e] else max(t - 1, 0)      # a done step's state is the next episode's
        moved = np.linalg.norm(np.asarray(traj.box_xy[s, e], float) - traj.box_xy0[e]) > moved_m
        arrived_before = np.isfinite(arrival[e]) and (t + 1) * traj.dt > arrival[e]
        phase = PHASES[2] if arrived_before else PHASES[1] if moved else PHASES[0]
        body = "both" if robot_out and box_out else "box" if box_out else "robot"
        out.append({"step": t, "body": body, "corridor": k, "phase": phase})
    return out


def _chain(corridors, n: int) -> np.ndarray:
    """``corridors`` as an (N, K, 4, 2) float array; ValueError naming the shape otherwise."""
    C = np.asarray(corridors, dtype=np.float64)
    if C.ndim != 4 or C.shape[0] != n or C.shape[2:] != (4, 2):
        raise ValueError(f"corridors must be (N={n}, K, 4, 2), got {C.shape}")
    return C


def _in_previous(traj, C) -> tuple[np.ndarray, np.ndarray]:
    """(T, N) bool each: robot base, box centre inside the corridor before the active one in the
    chain (False while the first one is active)."""
    from corridorpush.evaluation.planner import points_inside
    prev = np.asarray(traj.seq_index) - 1          # the corridor active before the current one
    robot_prev = np.zeros(prev.shape, dtype=bool)
    box_prev = np.zeros(prev.shape, dtype=bool)
    for e in range(prev.shape[1]):
        for k in range(C.shape[1]):
            at = prev[:, e] == k
            if at.any():
                robot_prev[at, e] = points_inside(traj.base_xy[at, e], C[e, k])
                box_prev[at, e] = points_inside(traj.box_xy[at, e], C[e, k])
    return robot_prev, box_prev


def _handoff_mask(traj, C, state_ok, outside, prev=None) -> np.ndarray:
    """(T, N) bool: the hand-off steps of :func:`classify_outside` (``prev``: the
    :func:`_in_previous` masks, computed here when not given)."""
    robot_prev, box_prev = _in_previous(traj, C) if prev is None else prev
    in_prev = (traj.robot_inside | robot_prev) & (traj.box_inside | box_prev)
    return outside & state_ok & in_prev         # a done step's state is the next episode's


def exit_table(exits: list[dict | None], arrived, mask) -> list[dict]:
    """The first exits (:func:`first_exits`) of the trials in ``mask`` counted by phase, body and
    corridor: one row each with its ``trials``, how many of them ``arrived`` and their ``ids``
    (trial indices, for ``evaluate --plot`` or a closer look)."""
    rows: dict[tuple, dict] = {}
    for e in np.flatnonzero(np.asarray(mask, bool)):
        x = exits[e]
        if x is None:
            continue
        key = (x["phase"], x["body"], x["corridor"])
        r = rows.setdefault(key, {"phase": key[0], "body": key[1], "corridor": key[2],
                                  "trials": 0, "arrived": 0, "ids": []})
        r["trials"] += 1
        r["arrived"] += int(bool(arrived[e]))
        r["ids"].append(int(e))
    order = {p: i for i, p in enumerate(PHASES)}
    return sorted(rows.values(), key=lambda r: (order[r["phase"]], r["corridor"], r["body"]))


def summarize(counts, arrived, success, groups: dict) -> list[dict]:
    """One row per named boolean mask of ``groups``: trials, success, arrived-but-outside, and
    of those the trials whose every outside step is a hand-off step."""
    rows = []
    for name, m in groups.items():
        m = np.asarray(m, bool)
        lost = m & arrived & ~success
        only = lost & (counts[:, 2] == 0)
        rows.append({"group": name, "trials": int(m.sum()),
                     "success_pct": 100.0 * float(success[m].mean()) if m.any() else 0.0,
                     "arrived_outside_pct": 100.0 * float(lost.sum()) / max(int(m.sum()), 1),
                     "handoff_only": int(only.sum()), "handoff_steps": int(counts[lost, 1].sum()),
                     "exit_steps": int(counts[lost, 2].sum()),
                     "success_if_handoff_counted_pct":
                         100.0 * float((success | only)[m].mean()) if m.any() else 0.0})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="policy file, checkpoint or run folder")
    p.add_argument("--trials", type=int, default=36, help="Table XI trials a cell (0: none)")
    p.add_argument("--sizes", type=float, nargs="+", default=[0.3, 0.4, 0.5])
    p.add_argument("--levels", type=int, nargs="+", default=[1, 2], choices=[1, 2])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--missions", nargs="*", default=[], help="mission names or files")
    p.add_argument("--repeats", type=int, default=4, help="envs a mission")
    p.add_argument("--episode-s", type=float, default=None,
                   help="horizon [s] (default: Table XI's 20 s and each mission's own)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if not 0 <= args.trials <= 10000:
        raise SystemExit(f"--trials {args.trials}: allowed range [0, 10000]")
    if not 1 <= args.repeats <= 4096:
        raise SystemExit(f"--repeats {args.repeats}: allowed range [1, 4096]")
    if args.trials == 0 and not args.missions:
        raise SystemExit("--trials 0 and no --missions: nothing to probe")
    from corridorpush.env import quiet_warp
    quiet_warp()
    from corridorpush.evaluation import harness
    from corridorpush.evaluation.missions import load_mission, run_mission
    policy = harness.checkpoint_policy(args.checkpoint, args.device)
    rows, exit_rows = [], []
    if args.trials:
        res = harness.evaluate(policy, harness.checkpoint_eval_config(args.checkpoint),
                               sizes=tuple(args.sizes), levels=tuple(args.levels),
                               trials=args.trials, device=args.device, seed=args.seed,
                               episode_s=args.episode_s)
        ts, out, tr = res.trials, res.outcomes, res.trajectories
        c = classify_outside(tr, ts.corridors)
        assert (c[:, 0] == out.violation_steps).all()      # the metrics' own outside steps
        groups = {f"Table XI L{lv}, {'one corridor' if k == 1 else 'two corridors'}":
                  (ts.level == lv) & (ts.seq_len == k) for lv in (1, 2) for k in (1, 2)}
        groups["Table XI, all"] = np.ones(len(ts), bool)
        rows += summarize(c, out.arrived, out.success, groups)
        exits = first_exits(tr, ts.corridors, out.first_arrival_time)
        exit_rows = exit_table(exits, out.arrived, np.ones(len(ts), bool))
    base = harness.checkpoint_config(args.checkpoint)
    for name in args.missions:
        m = load_mission(name)
        r = run_mission(m, policy, base, device=args.device, seed=args.seed,
                        repeats=args.repeats, episode_s=args.episode_s)
        tr, out = r.trajectories, r.outcomes
        chain = np.repeat(r.plan.corridors[None], args.repeats, 0)
        c = classify_outside(tr, chain)
        assert (c[:, 0] == out.violation_steps).all()
        rows += summarize(c, out.arrived, out.success, {f"mission {m.name}": np.ones(len(c), bool)})
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    meta = {"checkpoint": str(args.checkpoint), "trials_per_cell": args.trials,
            "sizes": args.sizes, "levels": args.levels,
            "seed": args.seed, "missions": args.missions, "repeats": args.repeats,
            "episode_s": args.episode_s, "device": args.device}
    (outdir / "handoff.json").write_text(json.dumps({"meta": meta, "rows": rows,
                                                     "first_exits": exit_rows}, indent=1))
    lines = ["| trials | n | success [%] | arrived but outside [%] | of them only at hand-offs | "
             "hand-off / exit steps | success counting hand-offs [%] |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['group']} | {r['trials']} | {r['success_pct']:.1f} | "
                     f"{r['arrived_outside_pct']:.1f} | {r['handoff_only']} | "
                     f"{r['handoff_steps']} / {r['exit_steps']} | "
                     f"{r['success_if_handoff_counted_pct']:.1f} |")
    if exit_rows:
        lines += ["", "First exit of each Table XI trial that has one (outside the active corridor "
                  "and the one before it):", "",
                  "| phase | outside | active corridor | trials | of them arrived |",
                  "|---|---|---:|---:|---:|"]
        lines += [f"| {r['phase']} | {r['body']} | C{r['corridor']} | {r['trials']} | "
                  f"{r['arrived']} |" for r in exit_rows]
    (outdir / "handoff.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
