"""A policy on the training tasks themselves: one episode per env, no pushes or disturbance
forces, curriculum at its last level. Beside the Table XI probe (bench/protocol_probe.py) this
tells whether a policy fails the task or fails on what Table XI changes.

    python bench/task_probe.py --checkpoint runs/full --envs 32 --corner-fraction 0 1

For each setting: how many envs brought the box to the final goal, how many turned the corner of
an L-shaped task (corner_fraction > 0: the box reached the first corridor's local goal and the
second corridor became active), how many fell, when they turned, and how many stayed inside:
``inside`` counts the envs that reached the final goal with robot base and box centre inside the
active corridor at every step (Table XI's success), ``outside_at_turn`` the envs that left it
within the first second after the switch (a hand-off lost: ``--override
corridor.handoff_fraction=1`` with ``--corner-fraction 0`` probes the hand-off tasks).
``--goal-angle`` and ``--random-axis-fraction`` set the training-task sampling (default: the
checkpoint's).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from corridorpush.evaluation.report import write_result_files


def probe(policy, cfg, envs: int, seed: int, episode_s: float | None) -> dict:
    import numpy as np
    import torch

    import corridorpush as cp

    sim = cp.Sim(cfg, num_envs=envs, device="cpu", seed=seed)
    obs = sim.reset()
    t = sim.task.arrays
    alive = np.ones(envs, bool)
    final, fell = np.zeros(envs, bool), np.zeros(envs, bool)
    turn_step = np.full(envs, -1)
    out_steps, out_turn = np.zeros(envs, int), np.zeros(envs, bool)
    second = int(round(1.0 / cfg.policy_dt))  # steps that count as "at the switch"
    steps = cfg.max_episode_steps if episode_s is None else int(round(episode_s / cfg.policy_dt))
    with torch.no_grad():
        for k in range(steps):
            out = sim.step(policy(obs.actor))
            obs = out.obs
            done = out.done.numpy().astype(bool)
            turned = alive & ~done & (t.seq_index.numpy() >= 1) & (turn_step < 0)
            turn_step[turned] = k
            outside = alive & ~done & ((t.robot_inside.numpy() < 0.5)
                                       | (t.box_inside.numpy() < 0.5))
            out_steps += outside
            out_turn |= outside & (turn_step >= 0) & (k - turn_step < second)
            final |= alive & (t.final_reached.numpy() > 0)
            fell |= alive & done & (t.terminated.numpy() > 0)
            alive &= ~done
    return {"envs": envs, "final_goal": int(final.sum()), "turned": int((turn_step >= 0).sum()),
            "fell": int(fell.sum()), "inside": int((final & (out_steps == 0)).sum()),
            "outside_at_turn": int(out_turn.sum()),
            "turn_time_s": sorted(round(float(s) * cfg.policy_dt, 2) for s in turn_step if s >= 0)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="model_*.pt (default: the shipped policy)")
    p.add_argument("--envs", type=int, default=32)
    p.add_argument("--corner-fraction", type=float, nargs="+", default=[0.0, 1.0])
    p.add_argument("--goal-angle", type=float, default=None)
    p.add_argument("--random-axis-fraction", type=float, default=None)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--episode-s", type=float, default=None)
    p.add_argument("--override", nargs="*", default=[], metavar="KEY=VALUE",
                   help="SimConfig overrides, e.g. solver_iterations=10")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 1:
        raise SystemExit(f"--envs {args.envs}: allowed range [1, inf)")
    from corridorpush.env import quiet_warp
    quiet_warp()
    from corridorpush.config import SimConfig, apply_overrides
    from corridorpush.evaluation import harness
    from corridorpush.learn.checkpoint import pretrained_path

    ck = args.checkpoint or str(pretrained_path("full"))
    saved = harness.checkpoint_config(ck) or SimConfig()
    policy = harness.checkpoint_policy(ck)
    rows = []
    for frac in args.corner_fraction:
        # pushes and disturbance forces off, the checkpoint's terrain (the evaluation config)
        cfg = harness.eval_config(saved, terrain=saved.terrain.kind)
        apply_overrides(cfg, args.override)
        cor = {"corner_fraction": frac, "curriculum": False}
        if args.goal_angle is not None:
            cor["goal_angle"] = args.goal_angle
        if args.random_axis_fraction is not None:
            cor["random_axis_fraction"] = args.random_axis_fraction
        cfg.corridor = dataclasses.replace(cfg.corridor, **cor)
        cfg.validate()
        rows.append({"corner_fraction": frac, **probe(policy, cfg, args.envs, args.seed,
                                                      args.episode_s)})
        print(json.dumps(rows[-1]), flush=True)
    write_result_files(args.out, "task_probe", {"checkpoint": ck, "seed": args.seed, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
