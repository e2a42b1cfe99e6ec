"""The navigation rewards (Table IV, r1-r11) along the walk round a resting box, from the Sim's
own reward kernels: does the shaping lead a robot round the box to push it back towards a goal
that lies behind it, or is there a valley on the way?

    python bench/reward_landscape.py --goal-angle 180 --goal-distance 2 --radius 0.75 --out out

One env per robot position: the start (``--box-distance`` before the box, as Table XI spawns
it), then points on an arc of ``--radius`` round the box centre from the robot's side (180
degrees) to the far side (0 degrees, the pushing stance for that goal). Each env is placed with
``Sim.set_task`` (flat ground, a corridor large enough to hold everything, no pushes), stepped
once with zero actions, and its ``task.reward_terms`` row is read: scale x term for r1-r11 (per
second; the step reward is ``policy_dt`` times their sum) and their sum, for the robot facing the
box and facing along the push direction. Robot and box stand still, so the motion terms (r2, r4-
r7, gated on speed) are 0: the table is the position part of the landscape, the part that decides
where a policy that stops is paid most.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

from corridorpush.evaluation.report import write_result_files


def arc_positions(box: np.ndarray, goal_dir: float, radius: float, box_distance: float,
                  angles_deg) -> list[tuple[str, np.ndarray]]:
    """(label, (x, y)) of the start and of the arc points; angles are measured from the push
    stance (0: the side of the box away from the goal; 180: the side towards it)."""
    away = goal_dir + math.pi                 # the stance side of the box: away from the goal
    out = [("start", box - box_distance * np.array([1.0, 0.0]))]
    for a in angles_deg:
        th = away + math.radians(a)           # positive: counter-clockwise from the stance
        out.append((f"arc {a:.0f} deg", box + radius * np.array([math.cos(th), math.sin(th)])))
    return out


def landscape(goal_angle_deg: float, goal_distance: float, radius: float, box_distance: float,
              angles_deg, device: str = "cpu") -> dict:
    """Rows {label, x, y, heading, terms {r1..r11: scale x term}, sum} for both headings."""
    import torch
    import warp as wp

    import corridorpush as cp
    from corridorpush.config import REWARD_NAMES

    if not (0.0 <= goal_angle_deg <= 180.0):
        raise ValueError(f"goal_angle = {goal_angle_deg} is outside the allowed range [0, 180] deg")
    if not (0.3 <= radius <= 3.0):
        raise ValueError(f"radius = {radius} is outside the allowed range [0.3, 3] m")
    if not (0.3 <= box_distance <= 5.0):
        raise ValueError(f"box_distance = {box_distance} is outside the allowed range [0.3, 5] m")
    if not (0.5 <= goal_distance <= 10.0):
        raise ValueError(f"goal_distance = {goal_distance} is outside the allowed range "
                         "[0.5, 10] m")
    box = np.array([box_distance, 0.0])      # robot starts at the origin, box ahead on +x
    goal_dir = math.radians(goal_angle_deg)  # box->goal direction against robot->box (+x)
    goal = box + goal_distance * np.array([math.cos(goal_dir), math.sin(goal_dir)])
    poses = arc_positions(box, goal_dir, radius, box_distance, angles_deg)
    n = len(poses)
    cfg = cp.preset("full")
    cfg.terrain.kind = "flat"
    cfg.rand.push_interval_s = 1e4
    cfg.num_envs = n
    sim = cp.Sim(cfg, num_envs=n, device=device, seed=0)
    sim.reset()
    lo = np.minimum.reduce([box, goal, *[p for _, p in poses]]) - 2.0
    hi = np.maximum.reduce([box, goal, *[p for _, p in poses]]) + 2.0
    room = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    nav = [k for k, name in enumerate(REWARD_NAMES) if name[0] == "r" and name[1].isdigit()]
    scales = np.asarray(cfg.reward.scales())[nav]
    rows = []
    for heading in ("box", "push"):
        yaw = [math.atan2(*(box - p)[::-1]) if heading == "box" else goal_dir for _, p in poses]
        ids = np.arange(n)
        sim.set_task(ids, np.repeat(room[None, None], n, 0), np.repeat(goal[None], n, 0),
                     robot_pose=np.array([[p[0], p[1], y] for (_, p), y in zip(poses, yaw)]),
                     box_pos=np.repeat(box[None], n, 0))
        sim.step(torch.zeros(n, 12, device=sim.device))
        terms = wp.to_torch(sim.task.arrays.reward_terms).cpu().numpy()[:, nav] * scales
        for i, (label, p) in enumerate(poses):
            rows.append({"label": label, "x": float(p[0]), "y": float(p[1]), "heading": heading,
                         "terms": {REWARD_NAMES[k].split("_")[0]: float(v)
                                   for k, v in zip(nav, terms[i])},
                         "sum": float(terms[i].sum())})
    return {"goal_angle_deg": goal_angle_deg, "goal_distance": goal_distance, "radius": radius,
            "box_distance": box_distance, "box": box.tolist(), "goal": goal.tolist(),
            "rows": rows}


def markdown(res: dict) -> str:
    names = list(res["rows"][0]["terms"])
    lines = [f"Goal {res['goal_distance']:g} m from the box at {res['goal_angle_deg']:g} deg to the "
             f"robot->box line; arc radius {res['radius']:g} m. Scale x term per second (flat "
             "ground, robot and box at rest).", ""]
    for heading, title in (("box", "robot facing the box"), ("push", "robot facing along the push")):
        lines += [f"**{title}**", "", "| position | " + " | ".join(names) + " | sum |",
                  "|---|" + "---:|" * (len(names) + 1)]
        for r in (r for r in res["rows"] if r["heading"] == heading):
            lines.append(f"| {r['label']} | " + " | ".join(f"{r['terms'][k]:.2f}" for k in names)
                         + f" | {r['sum']:.2f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--goal-angle", type=float, default=180.0,
                   help="box->goal direction against robot->box [deg, 0-180] (default 180)")
    p.add_argument("--goal-distance", type=float, default=2.0, help="box->goal [m] (default 2)")
    p.add_argument("--radius", type=float, default=0.75, help="arc radius round the box [m]")
    p.add_argument("--box-distance", type=float, default=1.5,
                   help="robot->box at the start [m] (Table XI: 1.5)")
    p.add_argument("--angles", type=float, nargs="+", default=[180, 150, 120, 90, 60, 30, 0],
                   help="arc points [deg from the push stance]")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=None, help="folder for landscape.json and landscape.md")
    args = p.parse_args(argv)
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    res = landscape(args.goal_angle, args.goal_distance, args.radius, args.box_distance,
                    args.angles, args.device)
    md = markdown(res)
    print(md)
    write_result_files(args.out, "landscape", res, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
