"""What the box did in the walk-round trials that a policy lost (CPU, from saved evaluations).

With the goal behind the box (the goal angle, robot->box against box->goal, of 135-180 degrees:
``report.goal_angles``) the robot must walk round the box before it pushes. The 30-minute runs
from scratch arrive in 55-64 % of Table XI's such trials, the shipped policy in 91 %
(docs/results.md). This bench sorts the trials that did not arrive by the box's distance to the
final goal at the end (``final_dist``) against the start:

* **never moved**: within ``--moved`` (0.1 m) of where it started from the goal: the robot never
  pushed it toward the goal, nor away (it stood, circled, or pushed it sideways);
* **pushed farther**: more than ``--moved`` farther from the goal: pushed from the side it was
  on, without the walk round;
* **closer, short**: more than ``--moved`` closer, not arrived.

Each results file is ``label=path`` or ``label=path:model`` (a file of ``corridorpush evaluate``
or ``report``; the model is needed where the file holds several):

    python bench/walkround_losses.py g46=docs/sample_eval/results_s50_g46at30.json.gz \\
        shipped=docs/sample_eval/results_s39.json.gz:full --out /tmp/walkround

Nothing is simulated there; a file written before ``final_dist`` was saved is refused by name.
With ``--checkpoint label=path`` the bench evaluates a policy on Table XI instead (``--trials``
a cell, ``--seed``; about 2.5 minutes for 72 on one core) and adds, from the recorded paths, how
the robot moved in the trials it lost unmoved against the ones it won (``approach``): whether its
base came within 0.2 m of the pushing stance (``report.stance_room``'s point behind the box, on
the line to C0's local goal), its closest approach to that stance and to the box's centre, its
path length, and the share of steps with its corridor cost on:

    python bench/walkround_losses.py --checkpoint g46=runs/g46/model_6100.pt --trials 72

Where a results file holds the corridors and box sizes, the bench also sorts the walk-round
trials by their **path room** (``path_room``): the most depth inside C0 that the robot's base
can keep on its way from the spawn round the box to the pushing stance (the bottleneck of the
best path on a grid, the box taken as a disc of the stance's radius about its centre). Below
``cost.corridor_buffer`` (0.05 m in the shipped config) every walk round to the stance puts the
base inside the buffer, where the corridor cost is on; each row gives, per bin of
``PATH_BINS``, the trials lost with the box unmoved and the trials in the bin.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from corridorpush.evaluation.planner import edge_distances
from corridorpush.evaluation.report import (STANCE_OFFSET, goal_angles, load_results,
                                            stance_point, write_result_files)

CATEGORIES = ("never_moved", "pushed_farther", "closer_short")
PATH_BINS = (-np.inf, 0.05, 0.1, 0.2, 0.3, np.inf)
"""Edges [m] of the path-room breakdown: below 0.05 m every way round enters the shipped
config's buffer; 0.05-0.1 m passes just outside it; 0.1-0.3 m is tight; 0.3 m and more roomy."""


def path_room(start, box, half: float, stance, corridor, res: float = 0.025) -> float:
    """The path room [m] of one walk round: the largest depth d inside the convex CCW polygon
    ``corridor`` (4, 2) such that the robot's base can go from ``start`` (2,) to ``stance`` (2,)
    on a grid of ``res`` [m] (8-connected) keeping at least d from every edge and at least
    ``half + STANCE_OFFSET`` (the stance's own distance, ``half`` [m] being half the box's larger
    planar edge) from the box's centre ``box`` (2,). -inf where no such path exists; never
    more than the depth at the stance's grid cell (about ``report.stance_room``)."""
    if not 0.005 <= res <= 0.2:
        raise ValueError(f"res = {res} is outside the allowed range [0.005, 0.2] m")
    v = np.asarray(corridor, float)
    lo, hi = v.min(axis=0) - res, v.max(axis=0) + res
    xs, ys = np.arange(lo[0], hi[0] + res, res), np.arange(lo[1], hi[1] + res, res)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    depth = -edge_distances(np.stack([gx, gy], -1).reshape(-1, 2), v).max(-1).reshape(gx.shape)
    reach = half + STANCE_OFFSET - 0.75 * res          # the stance's own cell stays free
    val = np.where(np.hypot(gx - box[0], gy - box[1]) >= reach, depth, -np.inf)

    def cell(p):
        return (int(np.clip(round((p[0] - xs[0]) / res), 0, len(xs) - 1)),
                int(np.clip(round((p[1] - ys[0]) / res), 0, len(ys) - 1)))

    s, g = cell(start), cell(stance)
    best = np.full(gx.shape, -np.inf)
    best[s] = val[s]
    nx, ny = gx.shape
    for _ in range(gx.size):                          # widest path: relax until nothing moves
        pad = np.pad(best, 1, constant_values=-np.inf)
        nb = best.copy()
        for dx in (0, 1, 2):
            for dy in (0, 1, 2):
                nb = np.maximum(nb, pad[dx:dx + nx, dy:dy + ny])
        new = np.minimum(nb, val)
        new[s] = val[s]
        if np.array_equal(new, best):
            break
        best = new
    return float(best[g])


def path_rooms(model, min_angle: float = 135.0, moved: float = 0.1, bins=PATH_BINS) -> dict:
    """Per bin of ``bins`` [m] of ``path_room`` over the walk-round trials of ``model`` (as in
    ``walkround_losses``; its trials need corridors and local goals, its ``trajectories`` the
    box sizes): ``trials``, ``never_moved``, ``arrived`` (lists, one entry a bin), and
    ``rooms`` [m], each walk-round trial's path room. None where the file lacks them."""
    tr, sizes = model.trials, getattr(model.trajectories, "box_size0", None)
    if sizes is None or getattr(tr, "corridors", None) is None:
        return None
    edges = np.asarray(bins, float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"path_rooms: bins = {list(bins)} must rise")
    behind, arrived, _, still = _walkrounds(tr, model.outcomes, min_angle, moved)
    i = np.flatnonzero(behind)
    corridors, goals = np.asarray(tr.corridors, float), np.asarray(tr.local_goals, float)
    sizes = np.asarray(sizes, float)
    stance = stance_point(tr.box_pos, goals[:, 0], sizes)
    half = 0.5 * sizes[:, :2].max(axis=1)
    start, box = np.asarray(tr.robot_pose, float)[:, :2], np.asarray(tr.box_pos, float)
    rooms = np.array([path_room(start[k], box[k], half[k], stance[k], corridors[k, 0])
                      for k in i])
    b = np.digitize(rooms, edges[1:-1])                # bin k: edges[k] <= room < edges[k + 1]
    arrived, still = arrived[i], still[i]
    n = len(edges) - 1
    return {"bins": [float(e) for e in edges], "rooms": rooms,
            "trials": [int((b == k).sum()) for k in range(n)],
            "never_moved": [int((still & (b == k)).sum()) for k in range(n)],
            "arrived": [int((arrived & (b == k)).sum()) for k in range(n)]}


def _walkrounds(trials, outcomes, min_angle: float, moved: float):
    """(behind, arrived, change, still), each (N,): the walk-round trials (bool), the arrived
    ones (bool), the box's change of distance to the goal from start to end [m] (> 0: farther;
    0 where there is no final distance, NaN in a saved file or inf in a fresh evaluation), and
    the walk rounds lost with the box within ``moved`` [m] of its start distance (bool)."""
    start = np.linalg.norm(np.asarray(trials.goal, float) - np.asarray(trials.box_pos, float),
                           axis=1)
    final = np.asarray(outcomes.final_dist, float)
    behind = goal_angles(trials) >= min_angle
    arrived = np.asarray(outcomes.arrived, bool)
    change = np.where(np.isfinite(final), final - start, 0.0)
    return behind, arrived, change, behind & ~arrived & (np.abs(change) <= moved)


def walkround_losses(model, min_angle: float = 135.0, moved: float = 0.1) -> dict:
    """Counts over the trials with a goal angle of at least ``min_angle`` [deg]: ``trials``,
    ``arrived``, and the ones not arrived by ``CATEGORIES`` (``moved`` [m], see the module
    docstring; a trial with no final distance counts as ``never_moved``). ``model``: a
    namespace of ``report.load_results`` (or trials and outcomes of a fresh evaluation)."""
    if not 0.0 <= min_angle < 180.0:
        raise ValueError(f"min_angle = {min_angle} is outside the allowed range [0, 180) deg")
    if not 0.0 < moved <= 5.0:
        raise ValueError(f"moved = {moved} is outside the allowed range (0, 5] m")
    if getattr(model.outcomes, "final_dist", None) is None:
        raise ValueError("the results file has no final_dist per trial (written before it was "
                         "saved): evaluate the policy again")
    behind, arrived, change, still = _walkrounds(model.trials, model.outcomes, min_angle, moved)
    lost = behind & ~arrived
    return {"trials": int(behind.sum()), "arrived": int((behind & arrived).sum()),
            "never_moved": int(still.sum()),
            "pushed_farther": int((lost & (change > moved)).sum()),
            "closer_short": int((lost & (change < -moved)).sum())}


def approach(trials, outcomes, traj, min_angle: float = 135.0, moved: float = 0.1,
             near: float = 0.2) -> dict:
    """How the robot moved in the walk-round trials, for the ones lost with the box unmoved
    (``never_moved``) and the ones that arrived (``arrived``): ``n``; ``near_stance``, trials
    whose base came within ``near`` [m] of the pushing stance at some step; medians of the
    closest approach to the stance and to the box's centre and of the base's path length [m];
    ``cost_out_pct``, the mean share [%] of steps with the robot's corridor cost on.
    ``trials``: protocol.TrialSet (box_pos, goal, robot_pose, local_goals); ``outcomes``:
    metrics.Outcomes; ``traj``: metrics.Trajectories (base_xy, box_xy (T, N, 2), box_xy0,
    box_size0, robot_cost_out)."""
    behind, arrived, _, still = _walkrounds(trials, outcomes, min_angle, moved)
    stance = stance_point(traj.box_xy0, np.asarray(trials.local_goals, float)[:, 0],
                          traj.box_size0)
    base, boxes = np.asarray(traj.base_xy, float), np.asarray(traj.box_xy, float)
    out = {}
    for name, mask in (("never_moved", still), ("arrived", behind & arrived)):
        i = np.flatnonzero(mask)
        if not len(i):
            out[name] = {"n": 0}
            continue
        to_stance = np.linalg.norm(base[:, i] - stance[i][None], axis=-1).min(axis=0)
        to_box = np.linalg.norm(base[:, i] - boxes[:, i], axis=-1).min(axis=0)
        path = np.linalg.norm(np.diff(base[:, i], axis=0), axis=-1).sum(axis=0)
        out[name] = {"n": int(len(i)), "near_stance": int((to_stance < near).sum()),
                     "stance_m": float(np.median(to_stance)), "box_m": float(np.median(to_box)),
                     "path_m": float(np.median(path)),
                     "cost_out_pct": float(100.0 * np.asarray(traj.robot_cost_out)[:, i].mean())}
    return out


def _evaluate(spec: str, trials: int, seed: int):
    from corridorpush.evaluation import harness
    if "=" not in spec:
        raise ValueError(f"--checkpoint {spec!r} must look like label=path")
    label, path = spec.split("=", 1)
    if not Path(path).exists():
        raise ValueError(f"--checkpoint {label}={path}: no such file")
    r = harness.evaluate(harness.checkpoint_policy(path, "cpu"),
                         harness.checkpoint_eval_config(path), trials=trials, device="cpu",
                         seed=seed)
    return label, r


def _model(spec: str):
    if "=" not in spec:
        raise ValueError(f"results {spec!r} must look like label=path or label=path:model")
    label, rest = spec.split("=", 1)
    path, _, name = rest.partition(":")
    models = load_results(path)
    if not name:
        if len(models) != 1:
            raise ValueError(f"results {path!r} holds {len(models)} models "
                             f"({', '.join(models)}): name one as label=path:model")
        name = next(iter(models))
    if name not in models:
        raise ValueError(f"results {path!r} has no model {name!r}; it has {', '.join(models)}")
    return label, models[name]


def _room_lines(rooms) -> list[str]:
    """The path-room table: per model and bin, walk rounds lost unmoved / arrived / trials."""
    known = [(k, v) for k, v in rooms if v is not None]
    if not known:
        return []
    e = known[0][1]["bins"]
    heads = [f"< {e[1]:g}" if k == 0 else f">= {e[k]:g}" if k == len(e) - 2
             else f"{e[k]:g}-{e[k + 1]:g}" for k in range(len(e) - 1)]
    out = ["", "By path room [m]: the most depth in C0 the base can keep walking round the box",
           "to the pushing stance (entries: never moved / arrived / trials)\n",
           "| model | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(heads)]
    for label, v in rooms:
        cells = (f"{a} / {b} / {n}" for a, b, n in zip(v["never_moved"], v["arrived"], v["trials"])
                 ) if v is not None else ["-"] * len(heads)
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    ap.add_argument("results", nargs="*", help="label=path or label=path:model")
    ap.add_argument("--min-angle", type=float, default=135.0,
                    help="lowest goal angle [deg] of a walk-round trial")
    ap.add_argument("--moved", type=float, default=0.1,
                    help="box-to-goal change [m] below which the box counts as not moved")
    ap.add_argument("--checkpoint", nargs="+", default=[],
                    help="label=path: evaluate these policies (CPU) and add how the robot moved")
    ap.add_argument("--trials", type=int, default=72, help="trials a Table XI cell (--checkpoint)")
    ap.add_argument("--seed", type=int, default=0, help="the trials' seed (--checkpoint)")
    ap.add_argument("--out", default=None, help="folder for walkround.md and walkround.json")
    args = ap.parse_args(argv)
    rows, moves, rooms = [], [], []
    try:
        if not args.results and not args.checkpoint:
            raise ValueError("give results files (label=path[:model]) or --checkpoint label=path")
        if args.checkpoint and not 1 <= args.trials <= 1000:
            raise ValueError(f"--trials = {args.trials} is outside the allowed range [1, 1000]")
        for spec in args.results:
            label, model = _model(spec)
            rows.append({"label": label, **walkround_losses(model, args.min_angle, args.moved)})
            rooms.append((label, path_rooms(model, args.min_angle, args.moved)))
        for spec in args.checkpoint:
            label, r = _evaluate(spec, args.trials, args.seed)
            m = SimpleNamespace(trials=r.trials, outcomes=r.outcomes, trajectories=r.trajectories)
            rows.append({"label": label, **walkround_losses(m, args.min_angle, args.moved)})
            rooms.append((label, path_rooms(m, args.min_angle, args.moved)))
            moves.append({"label": label, **approach(r.trials, r.outcomes, r.trajectories,
                                                     args.min_angle, args.moved)})
    except ValueError as e:
        print(f"walkround_losses: {e}", file=sys.stderr)
        return 2
    lines = [f"Lost walk rounds: trials with the goal {args.min_angle:g}-180 degrees off that did "
             "not arrive,", f"by the box's change of distance to the goal (more than "
             f"{args.moved:g} m)\n",
             "| model | trials | arrived | never moved | pushed farther | closer, short |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['trials']} | {r['arrived']} | "
                     + " | ".join(str(r[c]) for c in CATEGORIES) + " |")
    if moves:
        lines += ["", "How the robot moved (medians; near: base within 0.2 m of the pushing "
                  "stance at some step)\n",
                  "| model | outcome | n | near stance | to stance [m] | to box [m] | path [m] "
                  "| corridor cost on [%] |", "|---|---|---:|---:|---:|---:|---:|---:|"]
        for mv in moves:
            for name in ("never_moved", "arrived"):
                a = mv[name]
                cells = ([str(a["near_stance"])] + [f"{a[k]:.2f}" for k in
                                                    ("stance_m", "box_m", "path_m")]
                         + [f"{a['cost_out_pct']:.1f}"]) if a["n"] else ["-"] * 5
                lines.append(f"| {mv['label']} | {name.replace('_', ' ')} | {a['n']} | "
                             + " | ".join(cells) + " |")
    lines += _room_lines(rooms)
    print("\n".join(lines))
    if args.out:
        write_result_files(Path(args.out), "walkround", {
            "min_angle": args.min_angle, "moved": args.moved, "rows": rows, "moves": moves,
            "path_rooms": {k: v for k, v in rooms if v is not None}}, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
