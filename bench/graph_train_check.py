"""Training with ``train.graph_update`` and ``train.graph_collect`` beside eager training, end
to end, on the toy task.

    python bench/graph_train_check.py --device cuda:0 --envs 4096 --iterations 40 \
        --resume-iterations 20 --out gtc            # --no-collect: graph_update alone

``bench/update_bench.py`` replays the update alone; this runs the whole training loop of
``OnPolicyRunner`` twice from the same seed, once eager and once with each minibatch step
replayed as a CUDA graph and the learner's side of each rollout step as two
(``corridorpush.learn.collect``): collection, update, logging, a checkpoint, and a resume from
it in a new runner (a new optimizer state, so the graphs are captured anew) for
``--resume-iterations`` more. The env is the toy point mass (``corridorpush.learn.toy``, torch
only: no Warp, no Newton, so it runs on a machine without the wheels) with the shipped policy's
network sizes and PPO settings, TF32 off. It reports, per mode, the median collection and update
times per iteration, the first and last iterations' mean step reward, and how far the two runs'
records (losses, learning rate, rewards) and final weights lie apart: the graphed run passes
where they agree to 1e-4 (relative) at every iteration. A third run, eager again from the same
seed, is the control: how far two eager runs lie apart on this device (0 on a CPU; on a GPU,
atomics in the reductions can make two eager runs drift apart, and a graphed run that drifts no
further than that has trained as the eager one does). Writes ``graph_train_check.json`` and
``.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from corridorpush.config import TrainConfig  # noqa: E402
from corridorpush.evaluation.report import write_result_files  # noqa: E402
from corridorpush.learn.runner import OnPolicyRunner  # noqa: E402
from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from update_bench import device_name, max_rel_diff, spec, verdict  # noqa: E402

KEYS = ("mean_step_reward", "surrogate", "value_function", "approx_kl", "cost_value_function",
        "learning_rate")
SEED = 1


def _runner(envs: int, device, graph: bool, run_dir: str, collect: bool) -> OnPolicyRunner:
    env = PointMassCorridor(ToyConfig(), num_envs=envs, device=device, seed=SEED)
    shipped = spec()[0]           # the shipped policy's networks and PPO settings
    cfg = TrainConfig.from_dict({**shipped.to_dict(), "cat_p_max": TOY_CAT_P_MAX,
                                 "graph_update": graph, "graph_collect": graph and collect,
                                 "seed": SEED, "tf32": False,
                                 "save_interval": 10 ** 6})
    return OnPolicyRunner(env, cfg, run_dir, verbose=False, tensorboard=False)


def captured(r: OnPolicyRunner) -> bool:
    """Whether the runner holds its update, and its rollout where it has one, as CUDA graphs."""
    return r.alg.graph_captured and (r.static is None or r.static.graphed)


def record_diffs(ha: list[dict], hb: list[dict]) -> dict:
    """Per key of :data:`KEYS`, the largest relative difference of two runs' records."""
    return {k: max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-6) for a, b in zip(ha, hb, strict=True))
            for k in KEYS}


def train(envs: int, device, graph: bool, iterations: int, resume_iterations: int,
          root: str, name: str | None = None, collect: bool = True) -> dict:
    """One run: ``iterations``, a checkpoint, then ``resume_iterations`` in a new runner."""
    run_dir = os.path.join(root, name or ("graph" if graph else "eager"))
    runner = _runner(envs, device, graph, run_dir, collect)
    hist = runner.learn(iterations)
    graphed = captured(runner)
    if resume_iterations:
        runner = _runner(envs, device, graph, run_dir, collect)
        runner.load(run_dir)
        hist += runner.learn(resume_iterations)
        graphed = graphed and captured(runner)
    skip = min(3, len(hist) - 1)                      # compiles, the capture
    return {"history": [{k: h[k] for k in KEYS + ("collection_time", "learn_time")}
                        for h in hist],
            "collection_s": statistics.median(h["collection_time"] for h in hist[skip:]),
            "update_s": statistics.median(h["learn_time"] for h in hist[skip:]),
            "skipped_updates": sum(h["skipped_updates"] for h in hist),
            "graph_captured": graphed,
            "params": [p.detach().cpu() for p in runner.alg.params]}


def compare(a: dict, b: dict) -> dict:
    """Largest relative differences of two runs' records (per key) and final weights."""
    p_rel = max_rel_diff(a["params"], b["params"])
    return verdict(p_rel, record_diffs(a["history"], b["history"]), "max_rel_record_diff")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--resume-iterations", type=int, default=20)
    p.add_argument("--no-collect", action="store_true",
                   help="the graphed run without train.graph_collect (the update alone)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 2 or args.iterations < 1 or args.resume_iterations < 0:
        raise SystemExit(f"--envs {args.envs}, --iterations {args.iterations}, "
                         f"--resume-iterations {args.resume_iterations}: allowed --envs >= 2, "
                         "--iterations >= 1, --resume-iterations >= 0")
    device = torch.device(args.device)
    name = device_name(device)
    with tempfile.TemporaryDirectory() as root:
        runs = {mode: train(args.envs, device, mode == "graph", args.iterations,
                            args.resume_iterations, root, mode, not args.no_collect)
                for mode in ("eager", "graph", "eager_again")}
    check = compare(runs["eager"], runs["graph"])
    control = compare(runs["eager"], runs["eager_again"])
    graphed = "graph_update + graph_collect" if not args.no_collect else "graph_update"
    res = {"device": name, "torch": torch.__version__, "envs": args.envs, "graphed": graphed,
           "iterations": args.iterations, "resume_iterations": args.resume_iterations,
           "check": check, "control": control,
           "modes": {m: {k: v for k, v in r.items() if k != "params"} for m, r in runs.items()}}
    e, g = runs["eager"], runs["graph"]
    first = lambda r: r["history"][0]["mean_step_reward"]    # noqa: E731
    last = lambda r: r["history"][-1]["mean_step_reward"]    # noqa: E731
    n = args.iterations + args.resume_iterations
    text = "\n".join([
        f"# Training with {graphed} beside eager, toy task, {name}, {args.envs} envs", "",
        f"torch {torch.__version__}; {args.iterations} iterations, a checkpoint, "
        f"{args.resume_iterations} more in a resumed runner; TF32 off", "",
        f"| | eager | {graphed} |", "|---|---:|---:|",
        f"| update [ms] (median an iteration) | {e['update_s'] * 1e3:.1f} | "
        f"{g['update_s'] * 1e3:.1f} |",
        f"| collection [ms] | {e['collection_s'] * 1e3:.1f} | {g['collection_s'] * 1e3:.1f} |",
        f"| mean step reward, iteration 1 -> {n} | {first(e):.4f} -> {last(e):.4f} | "
        f"{first(g):.4f} -> {last(g):.4f} |",
        f"| skipped updates | {e['skipped_updates']} | {g['skipped_updates']} |",
        f"| CUDA graphs captured (both runners) | {e['graph_captured']} | "
        f"{g['graph_captured']} |", "",
        f"same training: {'passed' if check['passed'] else 'FAILED'}; largest relative "
        f"difference {max(check['max_rel_record_diff'].values()):.2e} in the records, "
        f"{check['max_rel_param_diff']:.2e} in the final weights",
        f"control (eager run again from the same seed): largest relative difference "
        f"{max(control['max_rel_record_diff'].values()):.2e} in the records, "
        f"{control['max_rel_param_diff']:.2e} in the final weights"]) + "\n"
    print(text, flush=True)
    if args.out:
        write_result_files(args.out, "graph_train_check", res, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
