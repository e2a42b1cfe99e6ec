"""Where a training iteration's time goes: the env steps, the learner's work around them, the update.

    python bench/profile_train.py --device cuda:0 --envs 4096 --iterations 3 \
        --checkpoint corridorpush/policies/full.pt --out prof_train [--graph-update]

``bench/env_steps.py`` times ``Sim.step`` alone (random actions, no learner). In training the
same 24 steps of an iteration also run the policy (sampling, values, cost values), the storage
writes, the statistics and the observation normalisers, and the update follows. This script
builds the training's own ``Sim`` and ``OnPolicyRunner`` as ``corridorpush train`` does (the
preset's config, or a ``--checkpoint``'s saved one as a resume takes it, with ``--set``
overrides; warm-started from that checkpoint so that the robot walks and pushes as in
training), checks the physics is sane (no NaN, robots standing, contacts present), then in one
run:

* ``steps only``: the rollout's ``num_steps_per_env`` policy steps driven by the policy's mean
  action computed once (no learner work between steps): the env's share;
* ``iterations``: ``--iterations`` whole learning iterations (``runner.learn``), with the
  runner's own collection / learning split;
* under ``torch.profiler`` (one more iteration): the host-side operators by self CPU time and
  the calls that make the host wait for the GPU (``cudaStreamSynchronize``,
  ``cudaDeviceSynchronize``, ``cudaEventSynchronize``, blocking ``cudaMemcpy``): each of these
  in the collection loop stalls the pipeline once per step;
* under ``torch.cuda.set_sync_debug_mode`` (one more iteration, CUDA): the Python lines whose
  torch operators synchronised, with counts;
* with ``--graph-update``: as many iterations again with ``train.graph_update`` on (each
  minibatch step of the update replayed as a captured CUDA graph), side by side;
* with ``--graph-collect``: as many again with the static rollout of ``train.graph_collect``
  (the learner's side of each rollout step as two CUDA graphs; the update as the rows before
  it had it), side by side.

Writes ``profile_train.json`` and ``profile_train.md`` under ``--out``. Runs on a CPU too (no
CUDA rows then).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from env_steps import sanity  # noqa: E402  (the bench's settle-and-check)
from update_bench import sync_sites as update_sync_sites  # noqa: E402
from corridorpush.evaluation.report import write_result_files  # noqa: E402

SYNC_CALLS = ("cudaStreamSynchronize", "cudaDeviceSynchronize", "cudaEventSynchronize",
              "cudaMemcpy", "cudaMemcpyAsync")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def train_configs(args):
    """(sim_cfg, train_cfg, checkpoint path | None) as ``corridorpush train`` assembles them:
    its own argument parser and config assembly (``learn.cli._configs``), so a ``checkpoint``
    (``--resume``) brings its saved configs as a resumed training does and ``config_from`` a
    checkpoint's config alone, then the ``--set`` overrides. ``args`` needs ``envs``,
    ``preset``, ``set`` and optionally ``checkpoint`` and ``config_from``."""
    from corridorpush.learn.cli import _configs, add_train_parser
    bad = [s for s in args.set if not s.startswith(("sim.", "train."))]
    if bad:
        raise ValueError(f"--set {bad[0]!r}: keys start with sim. or train.")
    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    argv = ["train", "--task", "push", "--num-envs", str(args.envs)]
    argv += ["--preset", args.preset] if args.preset else []   # else full, or the checkpoint's
    checkpoint, config_from = getattr(args, "checkpoint", None), getattr(args, "config_from", None)
    argv += ["--resume", checkpoint] if checkpoint else []
    argv += ["--config-from", config_from] if config_from else []
    argv += [a for kv in args.set for a in ("--set", kv)]
    _, sim_cfg, train_cfg, _, ck_path, _, _ = _configs(parser.parse_args(argv))
    return sim_cfg, train_cfg, ck_path


def build(args):
    """(sim, runner) as ``corridorpush train`` builds them (:func:`train_configs`); no run
    folder, no TensorBoard."""
    from corridorpush.learn.runner import OnPolicyRunner
    from corridorpush.sim import Sim

    sim_cfg, train_cfg, ck_path = train_configs(args)
    # the eager baseline unless --set asks for a graph; --graph-update and --graph-collect time
    # the graphs after it
    for key in ("graph_update", "graph_collect"):
        if not any(kv.startswith(f"train.{key}=") for kv in args.set):
            setattr(train_cfg, key, False)
    sim = Sim(sim_cfg, num_envs=args.envs, device=args.device, seed=0, validate_actions=False)
    runner = OnPolicyRunner(sim, train_cfg, None, sim_cfg=sim_cfg, tensorboard=False,
                            verbose=False)
    if ck_path is not None:
        runner.load(ck_path)
    return sim, runner


def time_steps_only(sim, runner, steps: int) -> float:
    """Seconds for ``steps`` env steps under one fixed action (the policy's mean, once)."""
    obs = sim.reset()
    with torch.inference_mode():
        a, _ = runner._observe(obs, update=False)
        act = runner.alg.policy.act_inference(a).clone()
    for _ in range(3):
        sim.step(act)
    _sync(runner.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(act)
    _sync(runner.device)
    return time.perf_counter() - t0


def profile_iteration(runner) -> dict:
    """One ``learn`` iteration under ``torch.profiler``: top host operators, host waits."""
    from torch.profiler import ProfilerActivity, profile
    acts = [ProfilerActivity.CPU]
    if runner.device.type == "cuda":
        acts.append(ProfilerActivity.CUDA)
    with profile(activities=acts) as prof:
        runner.learn(1)
    events = prof.key_averages()
    top = sorted(events, key=lambda e: -e.self_cpu_time_total)[:15]
    waits = {e.key: {"calls": e.count, "cpu_ms": e.self_cpu_time_total / 1e3}
             for e in events if e.key in SYNC_CALLS}
    return {"top_ops": [{"op": e.key, "calls": e.count, "self_cpu_ms": e.self_cpu_time_total / 1e3}
                        for e in top],
            "host_waits": waits}


def sync_sites(runner, depth: int = 4) -> list[dict]:
    """One ``learn`` iteration under ``torch.cuda.set_sync_debug_mode("warn")``: every torch
    operator that makes the host wait for the GPU warns, and the warning's Python stack (its
    last ``depth`` frames outside torch) names the line that called it. Returns the call sites
    by count (none on a CPU; Warp's own waits do not warn)."""
    if runner.device.type != "cuda":
        return []
    return update_sync_sites(lambda: runner.learn(1), depth)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--preset", default=None,
                   help="full, noc or noa (default: full, or the checkpoint's)")
    p.add_argument("--checkpoint", default=None,
                   help="policy or learner checkpoint to start from, with its saved configs (default: the "
                        "preset, fresh networks)")
    p.add_argument("--config-from", default=None, metavar="CHECKPOINT",
                   help="fresh networks with this checkpoint's saved configs (as corridorpush "
                        "train --config-from)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="sim.<field>=... or train.<field>=... (as corridorpush train --set)")
    p.add_argument("--graph-update", action="store_true",
                   help="after the eager iterations, time as many with train.graph_update on "
                        "(each minibatch step replayed as a CUDA graph), side by side")
    p.add_argument("--graph-collect", action="store_true",
                   help="then time as many with train.graph_collect on (the learner's side of "
                        "each rollout step as two CUDA graphs), side by side")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 1 or args.iterations < 1:
        raise SystemExit(f"--envs {args.envs} and --iterations {args.iterations}: "
                         "allowed range [1, inf)")
    from corridorpush.env import quiet_warp
    quiet_warp()
    sim, runner = build(args)
    check = sanity(sim)
    print(f"sanity: {check}", flush=True)
    if not check["sane"]:
        print("physics not sane: no timing", flush=True)
        return 1
    n_steps = runner.cfg.num_steps_per_env
    t_steps = time_steps_only(sim, runner, n_steps)
    runner._obs = None                 # the learner starts from a fresh reset
    runner.learn(1)                    # warm-up: captures, compiles
    recs = runner.learn(args.iterations)
    coll = sorted(r["collection_time"] for r in recs)
    learn = sorted(r["learn_time"] for r in recs)
    med = lambda xs: xs[len(xs) // 2]   # noqa: E731
    prof = profile_iteration(runner)
    prof["sync_sites"] = sync_sites(runner)
    graphed = None
    if args.graph_update:
        was = runner.alg.graph_update
        runner.alg.graph_update = True
        try:
            runner.learn(1)                # captures the minibatch step
            g_recs = runner.learn(args.iterations)
            graphed = {"learn_s": med(sorted(r["learn_time"] for r in g_recs)),
                       "collection_s": med(sorted(r["collection_time"] for r in g_recs)),
                       "approx_kl": [r["approx_kl"] for r in g_recs],
                       "skipped_updates": sum(r["skipped_updates"] for r in g_recs)}
        except Exception as e:   # a capture that fails is a result too
            graphed = {"error": f"{type(e).__name__}: {e}"[:400]}
        if not args.graph_collect:
            runner.alg.graph_update = was    # else the collect rows keep the graphed update
    prof["graph_update"] = graphed
    collected = None
    if args.graph_collect:
        from corridorpush.learn.collect import StaticRollout
        runner.static = StaticRollout(runner)
        try:
            runner.learn(1)                # captures the rollout's two bodies
            c_recs = runner.learn(args.iterations)
            collected = {"collection_s": med(sorted(r["collection_time"] for r in c_recs)),
                         "learn_s": med(sorted(r["learn_time"] for r in c_recs)),
                         "graph_update": runner.alg.graph_update,
                         "graphed": runner.static.graphed}
        except Exception as e:   # a capture that fails is a result too
            collected = {"error": f"{type(e).__name__}: {e}"[:400]}
    prof["graph_collect"] = collected
    n = args.envs
    res = {"device": torch.cuda.get_device_name(runner.device) if runner.device.type == "cuda"
           else "cpu", "envs": n, "steps_per_iteration": n_steps,
           "steps_only_s": t_steps, "collection_s": med(coll), "learn_s": med(learn),
           "steps_only_env_steps_per_s": n * n_steps / t_steps,
           "collection_env_steps_per_s": n * n_steps / med(coll),
           "training_env_steps_per_s": n * n_steps / (med(coll) + med(learn)),
           "learner_share_of_collection": 1.0 - t_steps / med(coll), **prof}
    lines = [f"# Training iteration, {res['device']}, {n} envs, {n_steps} steps an iteration", "",
             "| part | s an iteration | env-steps/s |", "|---|---:|---:|",
             f"| {n_steps} env steps alone (fixed action) | {t_steps:.3f} | "
             f"{res['steps_only_env_steps_per_s']:,.0f} |",
             f"| collection (policy + env + storage + statistics) | {med(coll):.3f} | "
             f"{res['collection_env_steps_per_s']:,.0f} |",
             f"| update | {med(learn):.3f} | |",
             f"| whole iteration | {med(coll) + med(learn):.3f} | "
             f"{res['training_env_steps_per_s']:,.0f} |", "",
             f"Learner's share of the collection time: "
             f"{100 * res['learner_share_of_collection']:.1f} %", "",
             "Host waits in one profiled iteration (collection and update):", ""]
    lines += [f"* `{k}`: {v['calls']} calls, {v['cpu_ms']:.1f} ms" for k, v in
              prof["host_waits"].items()] or ["* none"]
    lines += ["", "| operator | calls | self CPU [ms] |", "|---|---:|---:|"]
    lines += [f"| `{o['op']}` | {o['calls']} | {o['self_cpu_ms']:.1f} |" for o in prof["top_ops"]]
    if runner.device.type == "cuda":
        lines += ["", "torch operators that synchronised in one iteration (call site, innermost "
                  "first):", ""]
        lines += [f"* {r['calls']} x `{r['site']}`" for r in prof["sync_sites"]] or ["* none"]
    if graphed is not None:
        lines += ["", "With `train.graph_update` (same run, after the rows above):", ""]
        lines += ([f"* error: {graphed['error']}"] if "error" in graphed else
                  [f"* update {graphed['learn_s']:.3f} s an iteration (eager {med(learn):.3f} s), "
                   f"collection {graphed['collection_s']:.3f} s; "
                   f"{graphed['skipped_updates']} minibatch steps skipped"])
    if collected is not None:
        lines += ["", "With `train.graph_collect` (same run, after the rows above):", ""]
        lines += ([f"* error: {collected['error']}"] if "error" in collected else
                  [f"* collection {collected['collection_s']:.3f} s an iteration (eager "
                   f"{med(coll):.3f} s), update {collected['learn_s']:.3f} s "
                   f"({'graphed' if collected['graph_update'] else 'eager'}); rollout captured "
                   f"as CUDA graphs: {collected['graphed']}"])
    text = "\n".join(lines)
    print(text, flush=True)
    write_result_files(args.out, "profile_train", res, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
