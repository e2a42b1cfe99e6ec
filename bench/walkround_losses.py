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

Nothing is simulated; a file written before ``final_dist`` was saved is refused by name.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from corridorpush.evaluation.report import goal_angles, load_results, write_result_files

CATEGORIES = ("never_moved", "pushed_farther", "closer_short")


def walkround_losses(model, min_angle: float = 135.0, moved: float = 0.1) -> dict:
    """Counts over the trials with a goal angle of at least ``min_angle`` [deg]: ``trials``,
    ``arrived``, and the ones not arrived by ``CATEGORIES`` (``moved`` [m], see the module
    docstring; a trial with no final distance, NaN, counts as ``never_moved``). ``model``: a
    namespace of ``report.load_results``."""
    if not 0.0 <= min_angle < 180.0:
        raise ValueError(f"min_angle = {min_angle} is outside the allowed range [0, 180) deg")
    if not 0.0 < moved <= 5.0:
        raise ValueError(f"moved = {moved} is outside the allowed range (0, 5] m")
    final = model.outcomes.final_dist
    if final is None:
        raise ValueError("the results file has no final_dist per trial (written before it was "
                         "saved): evaluate the policy again")
    tr = model.trials
    start = np.linalg.norm(np.asarray(tr.goal, float) - np.asarray(tr.box_pos, float), axis=1)
    behind = goal_angles(tr) >= min_angle
    arrived = np.asarray(model.outcomes.arrived, bool)
    lost = behind & ~arrived
    change = np.nan_to_num(np.asarray(final, float) - start, nan=0.0)   # > 0: farther
    return {"trials": int(behind.sum()), "arrived": int((behind & arrived).sum()),
            "never_moved": int((lost & (np.abs(change) <= moved)).sum()),
            "pushed_farther": int((lost & (change > moved)).sum()),
            "closer_short": int((lost & (change < -moved)).sum())}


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    ap.add_argument("results", nargs="+", help="label=path or label=path:model")
    ap.add_argument("--min-angle", type=float, default=135.0,
                    help="lowest goal angle [deg] of a walk-round trial")
    ap.add_argument("--moved", type=float, default=0.1,
                    help="box-to-goal change [m] below which the box counts as not moved")
    ap.add_argument("--out", default=None, help="folder for walkround.md and walkround.json")
    args = ap.parse_args(argv)
    rows = []
    try:
        for spec in args.results:
            label, model = _model(spec)
            rows.append({"label": label, **walkround_losses(model, args.min_angle, args.moved)})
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
    print("\n".join(lines))
    if args.out:
        write_result_files(Path(args.out), "walkround", {"min_angle": args.min_angle,
                                                         "moved": args.moved, "rows": rows},
                           lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
