"""The PPO update alone, eager beside ``train.graph_update``, in one process: torch only.

    python bench/update_bench.py --device cuda:0 --envs 4096 --updates 8 --out upd

``bench/profile_train.py`` times the update inside a whole training iteration, and so needs the
Sim (Warp, Newton, MuJoCo Warp: three staging calls on the GPU machine before it can run). The
update itself is torch only: this script builds the learner of the shipped policy's training
config (``corridorpush/policies/full.pt``: its ``TrainConfig``, observation sizes, costs and
thresholds) at ``--envs`` envs, fills its rollout storage with synthetic transitions (normal
observations, the policy's own sampled actions, small rewards, non-negative costs, one env in
500 done a step) and, for the eager update and the graphed one side by side:

* ``fill``: the rollout's learner work (``act`` and ``process_env_step`` a step, then
  ``compute_returns``), timed apart from the env, which is not here;
* ``update``: ``--updates`` updates after two warm-ups (the graphed one captures at its first),
  each timed alone between device synchronisations;
* ``sync sites``: one more update under ``torch.cuda.set_sync_debug_mode("warn")``, the Python
  lines whose torch operators made the host wait (CUDA only);
* ``replay check``: with TF32 off, both learners from the same weights and the same rollouts
  and minibatch permutations over two updates (kappa 1 and kappa of iteration 5): the graphed
  update must take the eager one's steps (the check of
  ``tests/test_gpu.py::test_graph_update_replays_the_eager_update``, at the training's size).

On a CPU the graphed path runs its static step eagerly (no CUDA graph), so the two columns
time the same arithmetic there. Writes ``update_bench.json`` and ``update_bench.md`` under
``--out``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import traceback
import warnings

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from corridorpush.config import SimConfig, TrainConfig  # noqa: E402
from corridorpush.evaluation.report import write_result_files  # noqa: E402
from corridorpush.learn.checkpoint import read_checkpoint  # noqa: E402
from corridorpush.learn.modules import ActorCritic, CostCritic  # noqa: E402
from corridorpush.learn.ppo import PPO  # noqa: E402

SHIPPED = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "corridorpush", "policies", "full.pt")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def spec(path: str = SHIPPED) -> tuple[TrainConfig, dict, list[float]]:
    """(train config, dims, cost thresholds) of a policy or learner checkpoint."""
    ck = read_checkpoint(path)
    sim = SimConfig.from_dict(ck["configs"]["sim"])
    return TrainConfig.from_dict(ck["configs"]["train"]), dict(ck["dims"]), list(
        sim.cost.thresholds)


def build(cfg: TrainConfig, dims: dict, thresholds, envs: int, device, graph: bool,
          seed: int = 0) -> PPO:
    """The runner's learner (networks, PPO, storage) with ``graph_update`` set; the same
    weights for the same ``seed``."""
    c = TrainConfig.from_dict({**cfg.to_dict(), "graph_update": graph})
    torch.manual_seed(seed)
    pol = ActorCritic(dims["num_actor_obs"], dims["num_critic_obs"], dims["num_actions"],
                      c.actor_hidden_dims, c.critic_hidden_dims, c.init_noise_std).to(device)
    cc = CostCritic(dims["num_critic_obs"], dims["num_costs"], c.critic_hidden_dims).to(device)
    alg = PPO(pol, cc, c, thresholds, device)
    alg.init_storage(envs, dims["num_actor_obs"], dims["num_critic_obs"], dims["num_actions"])
    return alg


def fill(alg: PPO, envs: int, dims: dict, device, seed: int) -> None:
    """One rollout of synthetic transitions (see the module's docstring)."""
    g = torch.Generator(device=device).manual_seed(seed)
    torch.manual_seed(seed)
    r = lambda *s: torch.randn(*s, device=device, generator=g)   # noqa: E731
    k = dims["num_costs"]
    with torch.inference_mode():
        for _ in range(alg.cfg.num_steps_per_env):
            alg.act(r(envs, dims["num_actor_obs"]), r(envs, dims["num_critic_obs"]))
            done = torch.rand(envs, device=device, generator=g) < 0.002
            alg.process_env_step(0.1 * r(envs), 0.05 * r(envs, k).abs(), done,
                                 torch.zeros_like(done))
        alg.compute_returns(r(envs, dims["num_critic_obs"]))


def time_mode(alg: PPO, envs: int, dims: dict, device, updates: int) -> dict:
    fills, ups, outs = [], [], []
    for i in range(updates + 2):
        _sync(device)
        t0 = time.perf_counter()
        fill(alg, envs, dims, device, seed=100 + i)
        _sync(device)
        t1 = time.perf_counter()
        outs.append(alg.update(iteration=i))
        _sync(device)
        t2 = time.perf_counter()
        if i >= 2:                                  # two warm-ups: compiles, the capture
            fills.append(t1 - t0)
            ups.append(t2 - t1)
    return {"fill_s": statistics.median(fills), "update_s": statistics.median(ups),
            "update_s_all": ups, "skipped_updates": sum(o["skipped_updates"] for o in outs),
            "graphed": alg.graph_captured}


def sync_sites(fn, depth: int = 3) -> list[dict]:
    """Call ``fn()`` under ``torch.cuda.set_sync_debug_mode("warn")``; the call sites (last
    ``depth`` frames outside torch) of the operators that synchronised, by count."""
    sites: dict[str, dict] = {}

    def hook(message, category, filename, lineno, file=None, line=None):
        if "synchroniz" not in str(message):
            return
        frames = [f for f in traceback.extract_stack()[:-1] if "/torch/" not in f.filename
                  and "/warnings.py" not in f.filename][-depth:]
        if frames and frames[-1].name == "sync_sites":
            return                 # the debug mode's own first call (session 43: eager only)
        key = " <- ".join(f"{os.path.basename(f.filename)}:{f.lineno}" for f in reversed(frames))
        sites.setdefault(key, {"site": key, "calls": 0, "message": str(message)[:100]})
        sites[key]["calls"] += 1

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = hook
        torch.cuda.set_sync_debug_mode("warn")
        try:
            fn()
        finally:
            torch.cuda.set_sync_debug_mode(0)
    return sorted(sites.values(), key=lambda r: -r["calls"])


def device_name(device: torch.device) -> str:
    return (torch.cuda.get_device_name(device) if device.type == "cuda"
            else f"CPU ({os.cpu_count()} cores)")


@torch.no_grad()
def max_rel_diff(ps, qs) -> float:
    """Largest ``max|p - q| / max|p|`` over pairs of tensors (two learners' weights)."""
    return max(float((p - q).abs().max() / p.abs().max().clamp(min=1e-6))
               for p, q in zip(ps, qs, strict=True))


def replay_check(cfg, dims, thresholds, envs: int, device) -> dict:
    """Graphed against eager from the same weights, rollouts and permutations, TF32 off."""
    tf32 = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = False
    try:
        eager = build(cfg, dims, thresholds, envs, device, False, seed=7)
        graph = build(cfg, dims, thresholds, envs, device, True, seed=7)
        worst = {}
        for it, seed in ((0, 1), (5, 2)):
            outs = []
            for alg in (eager, graph):
                fill(alg, envs, dims, device, seed)
                torch.manual_seed(10 + seed)
                outs.append(alg.update(iteration=it))
            for key in ("surrogate", "value_function", "approx_kl", "cost_value_function",
                        "learning_rate"):
                a, b = outs[0][key], outs[1][key]
                rel = abs(a - b) / max(abs(a), 1e-6)
                worst[key] = max(worst.get(key, 0.0), rel)
        p_rel = max_rel_diff(eager.params, graph.params)
    finally:
        torch.backends.cuda.matmul.allow_tf32 = tf32
    return verdict(p_rel, worst, "max_rel_loss_diff")


def verdict(p_rel: float, worst: dict, key: str, tol: float = 1e-4) -> dict:
    """Passed where the weights and every compared quantity agree to ``tol`` (relative)."""
    ok = p_rel < tol and all(v < tol for v in worst.values())
    return {"passed": ok, "max_rel_param_diff": p_rel, key: worst}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--updates", type=int, default=8)
    p.add_argument("--checkpoint", default=SHIPPED,
                   help="checkpoint whose training config and sizes to use (default: shipped)")
    p.add_argument("--no-check", action="store_true", help="skip the replay check")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.envs < 2 or args.updates < 1:
        raise SystemExit(f"--envs {args.envs} and --updates {args.updates}: allowed --envs >= "
                         "2, --updates >= 1")
    device = torch.device(args.device)
    cfg, dims, thresholds = spec(args.checkpoint)
    name = device_name(device)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = bool(cfg.tf32)
    res = {"device": name, "torch": torch.__version__, "envs": args.envs,
           "samples": args.envs * cfg.num_steps_per_env,
           "minibatch_steps": cfg.num_learning_epochs * cfg.num_mini_batches, "modes": {}}
    algs = {}
    for mode, graph in (("eager", False), ("graph", True)):
        algs[mode] = build(cfg, dims, thresholds, args.envs, device, graph)
        res["modes"][mode] = time_mode(algs[mode], args.envs, dims, device, args.updates)
        print(f"{mode}: update {res['modes'][mode]['update_s'] * 1e3:.1f} ms, fill "
              f"{res['modes'][mode]['fill_s'] * 1e3:.1f} ms", flush=True)
    if device.type == "cuda":
        for mode, alg in algs.items():
            fill(alg, args.envs, dims, device, seed=999)
            res["modes"][mode]["sync_sites"] = sync_sites(lambda a=alg: a.update(iteration=3))
    if not args.no_check:
        res["replay_check"] = replay_check(cfg, dims, thresholds, args.envs, device)
    e, g = res["modes"]["eager"], res["modes"]["graph"]
    res["graph_over_eager"] = g["update_s"] / e["update_s"]
    lines = [f"# The PPO update alone, {name}, {args.envs} envs "
             f"({res['samples']} samples, {res['minibatch_steps']} minibatch steps)", "",
             f"torch {torch.__version__}; shipped training config; synthetic rollouts", "",
             "| | eager | graph_update |", "|---|---:|---:|",
             f"| update [ms] (median of {args.updates}) | {e['update_s'] * 1e3:.1f} | "
             f"{g['update_s'] * 1e3:.1f} |",
             f"| rollout's learner work [ms] | {e['fill_s'] * 1e3:.1f} | "
             f"{g['fill_s'] * 1e3:.1f} |",
             f"| CUDA graph captured | {e['graphed']} | {g['graphed']} |", "",
             f"graphed / eager update: {res['graph_over_eager']:.3f}"]
    if "replay_check" in res:
        rc = res["replay_check"]
        lines += ["", f"replay check (TF32 off, two updates): "
                  f"{'passed' if rc['passed'] else 'FAILED'}; largest relative parameter "
                  f"difference {rc['max_rel_param_diff']:.2e}"]
    for mode in ("eager", "graph"):
        sites = res["modes"][mode].get("sync_sites")
        if sites is not None:
            lines += ["", f"Host waits in one {mode} update: "
                      f"{sum(s['calls'] for s in sites)}"]
            lines += [f"* {s['calls']} x `{s['site']}`" for s in sites[:12]]
    text = "\n".join(lines) + "\n"
    print(text, flush=True)
    if args.out:
        write_result_files(args.out, "update_bench", res, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
