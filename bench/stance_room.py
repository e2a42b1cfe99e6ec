"""Room behind the box: Table XI's first corridors against the training corridors (CPU).

Where the robot's base stands to push the box straight at the first local goal (the pushing
stance, ``report.stance_room``: the box's half size plus 0.15 m behind its centre) and how deep
inside the first corridor that point lies. Table XI's C0 is a random rectangle about robot and box
grown by Size, so the stance often sits near an edge or outside; the training corridors hold the
stance of a walk round by construction (``corridor.walkround_clearance``), at least the margin
inside. This bench draws the first corridor of ``--resets`` training episodes per setting (the
curriculum at its last level, as after training) and prints the share of corridors in each bin
of the evaluation's push-stance breakdown, beside the same shares of a saved Table XI evaluation
(default: session 36's shipped policy's, ``docs/sample_eval/results_s36.json.gz``, with its
success rate per bin; ``results_s37.json.gz`` holds today's beside it).

    python bench/stance_room.py --envs 256 --resets 4 --clearance-min none 0 --out /tmp/room

Nothing is simulated beyond the reset: the robot and box spawn and the corridor draw of
``Sim.reset`` are what is measured.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from corridorpush.evaluation.report import (STANCE_BINS, bin_label, bin_mask, goal_angles,
                                            load_results, stance_room, write_result_files)

SAMPLE = Path(__file__).resolve().parents[1] / "docs" / "sample_eval" / "results_s36.json.gz"


def bin_shares(room: np.ndarray, bins=STANCE_BINS) -> list[float]:
    """Share [%] of ``room`` in each bin of ``bins``."""
    return [100.0 * float(bin_mask(room, bins, k).mean()) if len(room) else math.nan
            for k in range(len(bins) - 1)]


def training_rooms(clearance_min, envs: int, resets: int, seed: int, overrides) -> dict:
    """Stance room of the first corridor of ``envs * resets`` training episodes, and whether the
    robot had to walk round the box (the goal more than 90 degrees off the robot->box line)."""
    import corridorpush as cp
    from corridorpush.config import SimConfig, apply_overrides

    cfg = SimConfig()
    cfg.terrain.kind = "flat"
    cfg.corridor.curriculum = False          # the last level: zeta 0, margin U[0.2, 0.6]
    cfg.corridor.walkround_clearance_min = clearance_min
    apply_overrides(cfg, overrides)
    cfg.validate()
    sim = cp.Sim(cfg, num_envs=envs, device="cpu", seed=seed)
    rooms, angles = [], []
    for _ in range(resets):
        sim.reset()
        t = sim.task.arrays
        box = sim.state.box_pos.numpy()[:, :2].astype(float)
        robot = sim.state.base_pos.numpy()[:, :2].astype(float)
        corridor = t.corridor.numpy().astype(float)[:, None]
        goal = t.local_goal.numpy().astype(float)
        trials = SimpleNamespace(box_pos=box, corridors=corridor, local_goals=goal[:, None],
                                 robot_pose=np.concatenate([robot, np.zeros((envs, 1))], 1),
                                 goal=goal)
        rooms.append(stance_room(trials, sim.state.box_size.numpy()))
        angles.append(goal_angles(trials))
    return {"room": np.concatenate(rooms), "angle": np.concatenate(angles)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--resets", type=int, default=4, help="resets of all envs per setting")
    p.add_argument("--clearance-min", nargs="+", default=["none", "0"],
                   help="corridor.walkround_clearance_min values ('none': no draw)")
    p.add_argument("--results", default=str(SAMPLE),
                   help="a saved Table XI evaluation (results.json[.gz])")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--override", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 1 or args.resets < 1:
        raise SystemExit(f"--envs {args.envs} / --resets {args.resets}: allowed range [1, inf)")
    mins = []
    for v in args.clearance_min:
        try:
            mins.append(None if v.lower() == "none" else float(v))
        except ValueError:
            raise SystemExit(f"--clearance-min {v!r}: a number in [-0.3, "
                             "walkround_clearance] or 'none'") from None
    from corridorpush.env import quiet_warp
    quiet_warp()

    labels = [bin_label(lo, hi, 1) for lo, hi in zip(STANCE_BINS[:-1], STANCE_BINS[1:])]
    head = "| corridors | n | " + " | ".join(f"{b} m" for b in labels) + " |"
    lines = [head, "|" + "---|" * (len(labels) + 2)]
    rows = []
    models = load_results(args.results)
    for name, m in models.items():
        room = stance_room(m.trials, m.trajectories.box_size0)
        behind = goal_angles(m.trials) > 90.0
        succ = np.asarray(m.outcomes.success, bool)
        for tag, sel in (("all", np.ones(len(room), bool)), ("goal > 90 deg", behind)):
            share = bin_shares(room[sel])
            rate = [100.0 * succ[sel & b].mean() if (sel & b).any() else math.nan
                    for b in (bin_mask(room, STANCE_BINS, k) for k in range(len(labels)))]
            rows.append({"corridors": f"Table XI ({name}), {tag}", "n": int(sel.sum()),
                         "share": share, "success": rate})
            lines.append(f"| Table XI, {tag} (success of {name} %) | {int(sel.sum())} | "
                         + " | ".join(f"{s:.1f} ({r:.0f})" for s, r in zip(share, rate)) + " |")
    for lo in mins:
        tr = training_rooms(lo, args.envs, args.resets, args.seed, args.override)
        for tag, sel in (("all", np.ones(len(tr["room"]), bool)),
                         ("goal > 90 deg", tr["angle"] > 90.0)):
            share = bin_shares(tr["room"][sel])
            rows.append({"corridors": f"training, clearance_min {lo}, {tag}",
                         "n": int(sel.sum()), "share": share})
            lines.append(f"| training, walkround_clearance_min {lo}, {tag} | {int(sel.sum())} | "
                         + " | ".join(f"{s:.1f}" for s in share) + " |")
    text = ("Share of first corridors [%] by the depth in C0 of the pushing stance (Table XI: "
            "the policy's success % in that bin in brackets)\n\n" + "\n".join(lines) + "\n")
    print(text)
    if args.out:
        write_result_files(args.out, "stance_room", {"rows": rows, "args": vars(args)}, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
