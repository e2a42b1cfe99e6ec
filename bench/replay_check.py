"""Does the graphed learner train on the Sim as the eager one does, at the training's size?

    python bench/replay_check.py --device cuda:0 --envs 4096 --iterations 4 \
        --config-from corridorpush/policies/full.pt --out rc      # --modes update collect

Two training runs of the Sim cannot say: its contact solve on CUDA need not repeat to the bit,
and Adam makes rounding-size differences steps of the learning rate's size
(``corridorpush/learn/replay.py``). Here, for each mode, a learner trains on the Sim for
``--iterations`` while every env output and action is recorded, then an eager learner from the
same seed trains on a replay of those outputs, and a second eager one on the replay again (the
control, the eager learner's own repeatability on this device). The modes: ``update`` (the
first learner with ``train.graph_update``, its rollout eager: what sessions 44 and 46 trained
with), ``collect`` (``train.graph_update`` and ``train.graph_collect``) and ``eager`` (the
first learner eager too: the method's own check). The config is the one ``corridorpush train``
would use (the preset, or ``--config-from``'s checkpoint, with ``--set`` overrides), TF32 as it
says. Per mode and iteration it reports the largest action gap to the first learner (and the
control's), how far the records (losses, learning rate, rewards) lie apart, and the trained
networks' outputs on the last rollout's observations, and the Sim's echo: how far the action
each recorded observation says the Sim applied lies from the one the first learner gave it
(``replay.sim_action_echo``: a stale read between torch and Warp, which a replay cannot see). A
mode passes where every iteration's actions and echoes agree within ``--tol`` (absolute;
actions are of order 1). First it checks that the
physics is sane (robots standing, no NaN, feet in contact). Writes ``replay_check.json`` and
``.md`` under ``--out``.

``--lockstep N`` then runs each mode's first learner and an eager one in lockstep over N
iterations of a fresh Sim (``corridorpush.learn.replay.lockstep_check``): ``--chunk``
iterations recorded, then replayed to the eager one and let go, so memory holds one chunk
however long the check (at 4 096 envs some 0.35 GB of the Sim's outputs an iteration); with
``--resume-every`` both save and go on in new runners that often, as a training's commands do.
It stops at the first chunk whose actions part, and names the iteration. What it answers that
the short check cannot: whether the graph stays the eager update through hundreds of updates
(sessions 44-47: the graphed runs learned less per iteration than the eager ones)::

    python bench/replay_check.py --device cuda:0 --envs 4096 --iterations 4 --resume-at 2 \
        --modes update --lockstep 300 --chunk 2 --resume-every 100 \
        --config-from corridorpush/policies/full.pt --out rc
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from corridorpush.evaluation.report import write_result_files  # noqa: E402
from corridorpush.learn.replay import (lockstep_check, network_outputs, replay_check,  # noqa: E402
                                       sim_action_echo)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from env_steps import sanity  # noqa: E402
from graph_train_check import captured, record_diffs  # noqa: E402
from profile_train import train_configs  # noqa: E402
from update_bench import device_name  # noqa: E402

MODES = {"eager": (False, False), "update": (True, False), "collect": (True, True)}


def runner_factory(sim_cfg, train_cfg, mode: str, run_root=None, save_interval: int = 0):
    """``make(env, first)`` for the checks: ``first`` is the mode's learner, else eager. With
    ``run_root`` each writes into its own run folder there (``first`` / ``replayed``) as a
    training does, its checkpoints every ``save_interval`` iterations; else no files."""
    from corridorpush.learn.runner import OnPolicyRunner
    graph_update, graph_collect = MODES[mode]

    def make(env, first: bool) -> OnPolicyRunner:
        files = run_root is not None and save_interval > 0
        every = save_interval if files else 10 ** 6
        cfg = train_cfg.from_dict({**train_cfg.to_dict(), "save_interval": every,
                                   "graph_update": graph_update and first,
                                   "graph_collect": graph_collect and first})
        run_dir = Path(run_root) / ("first" if first else "replayed") if files else None
        return OnPolicyRunner(env, cfg, run_dir, sim_cfg=sim_cfg, verbose=False,
                              tensorboard=False)
    return make


def check_mode(mode: str, sim_cfg, train_cfg, args) -> dict:
    from corridorpush.sim import Sim
    graph_update, graph_collect = MODES[mode]
    sim = Sim(sim_cfg, num_envs=args.envs, device=args.device, seed=0, validate_actions=False)
    res = replay_check(sim, runner_factory(sim_cfg, train_cfg, mode), args.iterations,
                       args.resume_at, echo=sim_action_echo)
    long = None
    if args.lockstep:
        with tempfile.TemporaryDirectory() as tmp:   # the runs' folders, as a training writes
            long = lockstep(sim_cfg, runner_factory(sim_cfg, train_cfg, mode, tmp,
                                                    args.save_interval), args)
            long["checkpoints_written"] = {       # model_<it>.pt each runner's folder holds
                side: len(list((Path(tmp) / side).glob("model_[0-9]*.pt")))
                for side in ("first", "replayed")}
    first, replayed = res["first"], res["replayed"]
    rec = record_diffs(res["history_first"], res["history_replayed"])
    obs = (first.alg.storage.actor_obs, first.alg.storage.critic_obs)
    outs = [network_outputs(r, *obs) for r in (first, replayed)]
    net = max(float((a - b).abs().max()) for a, b in zip(*outs, strict=True))
    k = first.cfg.num_steps_per_env
    over = [i for i, g in enumerate(res["step_gap"]) if g > args.tol]
    # where a graph first differs: step 0 of iteration 1 is before any update, so a gap there is
    # the rollout's; from the first step of iteration 2 on it follows an update
    first_over = None if not over else {"iteration": over[0] // k + 1, "step": over[0] % k}
    short_ok = max(res["gap"] + res["echo_gap"]) <= args.tol
    return {"graph_update": graph_update, "graph_collect": graph_collect,
            "graphs_captured": captured(first), "gap": res["gap"],
            "control_gap": res["control_gap"], "first_gap_over_tol": first_over,
            "max_rel_record_diff": rec,
            "max_network_output_diff": net,
            "mean_step_reward": [h["mean_step_reward"] for h in res["history_first"]],
            "echo_gap": res["echo_gap"],
            "lockstep": long, "replay_passed": short_ok,
            "passed": short_ok and (long is None or long["passed"])}


def lockstep(sim_cfg, make, args) -> dict:
    """The same learners over ``--lockstep`` iterations of a fresh Sim, ``--chunk`` at a time
    (``corridorpush.learn.replay.lockstep_check``), resumed every ``--resume-every``."""
    from corridorpush.sim import Sim
    sim = Sim(sim_cfg, num_envs=args.envs, device=args.device, seed=0, validate_actions=False)
    t0 = time.perf_counter()

    def progress(done: int, gap: list[float]) -> None:
        if done % 20 < args.chunk or done == args.lockstep or gap[-1] > args.tol:
            print(f"lockstep: {done}/{args.lockstep} iterations, largest gap {max(gap):.1e} "
                  f"(last {gap[-1]:.1e}), {time.perf_counter() - t0:.0f} s", flush=True)
    res = lockstep_check(sim, make, args.lockstep, args.chunk, args.resume_every, args.tol,
                         progress, echo=sim_action_echo)
    seconds = time.perf_counter() - t0
    gap, echo = res["gap"], res["echo_gap"]
    over = [i for i, (g, e) in enumerate(zip(gap, echo, strict=True)) if max(g, e) > args.tol]
    hist = res["history_first"]
    return {"iterations": res["iterations"], "chunk": args.chunk,
            "resume_every": args.resume_every, "save_interval": args.save_interval,
            "resumes": res["resumes"], "stopped": res["stopped"], "seconds": seconds,
            "gap": gap, "max_gap": max(gap), "echo_gap": echo, "max_echo_gap": max(echo),
            "first_iteration_over_tol": None if not over else over[0] + 1,
            "max_rel_record_diff": record_diffs(hist, res["history_replayed"]),
            "mean_step_reward": [hist[0]["mean_step_reward"], hist[-1]["mean_step_reward"]],
            "passed": not over}


def where(first: dict | None) -> str:
    """The first step whose gap is over the tolerance, as "iteration i, step s", or "-"."""
    return "-" if first is None else f"iteration {first['iteration']}, step {first['step']}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--iterations", type=int, default=4)
    p.add_argument("--modes", nargs="+", default=["update", "collect"], choices=tuple(MODES))
    p.add_argument("--preset", default=None, help="full, noc or noa (default: full)")
    p.add_argument("--config-from", default=None,
                   help="checkpoint whose saved config to train with (a new run, from scratch)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--resume-at", type=int, default=None,
                   help="every learner saves a checkpoint at this iteration and goes on in a "
                        "new runner loaded from it (its graphs captured anew)")
    p.add_argument("--lockstep", type=int, default=0, metavar="N",
                   help="also run each mode's learners in lockstep over N iterations of a "
                        "fresh Sim, a chunk at a time (memory for one chunk; 0: not)")
    p.add_argument("--chunk", type=int, default=2,
                   help="iterations recorded, then replayed, at a time in --lockstep")
    p.add_argument("--resume-every", type=int, default=None,
                   help="in --lockstep, both learners save and go on in new runners every "
                        "this many iterations (a multiple of --chunk)")
    p.add_argument("--save-interval", type=int, default=None, metavar="N",
                   help="in --lockstep, both learners write their run folder (progress, "
                        "model_<it>.pt, model_latest.pt) every N iterations, as a training "
                        "does (default: the config's train.save_interval; 0: no files)")
    p.add_argument("--tol", type=float, default=1e-4,
                   help="largest action gap [action units] a mode passes with")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 1 or args.iterations < 1 or not args.tol > 0:
        raise SystemExit(f"--envs {args.envs}, --iterations {args.iterations}, --tol "
                         f"{args.tol}: allowed --envs >= 1, --iterations >= 1, --tol > 0")
    if args.lockstep < 0 or args.chunk < 1:
        raise SystemExit(f"--lockstep {args.lockstep}, --chunk {args.chunk}: allowed "
                         "--lockstep >= 0, --chunk >= 1")
    if args.resume_every is not None and (args.resume_every < args.chunk
                                          or args.resume_every % args.chunk):
        raise SystemExit(f"--resume-every {args.resume_every}: allowed a multiple of --chunk "
                         f"{args.chunk}")
    if args.resume_at is not None and not 1 <= args.resume_at < args.iterations:
        raise SystemExit(f"--resume-at {args.resume_at}: allowed range [1, "
                         f"{args.iterations - 1}] (below --iterations {args.iterations})")
    if args.save_interval is not None and args.save_interval < 0:
        raise SystemExit(f"--save-interval {args.save_interval}: allowed >= 0 (0: no files)")
    sim_cfg, train_cfg, _ = train_configs(args)
    if args.save_interval is None:
        args.save_interval = train_cfg.save_interval
    from corridorpush.sim import Sim
    sane = sanity(Sim(sim_cfg, num_envs=min(args.envs, 256), device=args.device, seed=0,
                      validate_actions=False))
    if not sane["sane"]:
        raise SystemExit(f"physics not sane, nothing compared: {sane}")
    name = device_name(torch.device(args.device))
    modes = {m: check_mode(m, sim_cfg, train_cfg, args) for m in args.modes}
    res = {"device": name, "torch": torch.__version__, "envs": args.envs,
           "iterations": args.iterations, "resume_at": args.resume_at,
           "tf32": bool(train_cfg.tf32), "tol": args.tol,
           "sanity": sane, "modes": modes}
    lines = [f"# Graphed learner against eager on a replay of its Sim, {name}, {args.envs} envs",
             "", f"torch {torch.__version__}; {args.iterations} iterations a mode of "
             f"{train_cfg.num_steps_per_env} steps"
             + (f", a checkpoint and a new runner after iteration {args.resume_at}"
                if args.resume_at else "")
             + f"; TF32 {'on' if train_cfg.tf32 else 'off'}; "
             f"sanity: {sane['standing_share']:.0%} standing, {sane['contacts_per_env']:.1f} "
             "contacts an env", "",
             "| mode | captured | action gap by iteration | control gap | Sim's echo | "
             "records (rel.) | networks | first gap > tol | passed |",
             "|---|---|---|---|---:|---:|---:|---|---|"]
    for m, r in modes.items():
        gaps = " ".join(f"{g:.1e}" for g in r["gap"])
        lines.append(f"| {m} | {r['graphs_captured']} | {gaps} | {max(r['control_gap']):.1e} | "
                     f"{max(r['echo_gap']):.1e} | "
                     f"{max(r['max_rel_record_diff'].values()):.1e} | "
                     f"{r['max_network_output_diff']:.1e} | {where(r['first_gap_over_tol'])} | "
                     f"{'yes' if r['replay_passed'] else 'NO'} |")
    longs = {m: r["lockstep"] for m, r in modes.items() if r["lockstep"]}
    if longs:
        lines += ["", f"In lockstep ({args.chunk} iterations recorded, then replayed, at a time"
                  + (f"; both resumed in new runners every {args.resume_every}"
                     if args.resume_every else "")
                  + (f"; both write their run folders, checkpoints every {args.save_interval}"
                     if args.save_interval else "") + "):", "",
                  "| mode | iterations | resumes | largest gap | Sim's echo | "
                  "first iteration > tol | records (rel.) | step reward first -> last | s | "
                  "passed |", "|---|---:|---:|---:|---:|---:|---:|---|---:|---|"]
        for m, q in longs.items():
            w = q["mean_step_reward"]
            lines.append(f"| {m} | {q['iterations']} | {q['resumes']} | {q['max_gap']:.1e} | "
                         f"{q['max_echo_gap']:.1e} | "
                         f"{q['first_iteration_over_tol'] or '-'} | "
                         f"{max(q['max_rel_record_diff'].values()):.1e} | "
                         f"{w[0]:.3f} -> {w[1]:.3f} | {q['seconds']:.0f} | "
                         f"{'yes' if q['passed'] else 'NO'} |")
    text = "\n".join(lines) + "\n"
    print(text, flush=True)
    if args.out:
        write_result_files(args.out, "replay_check", res, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
