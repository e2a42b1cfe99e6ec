"""Where the GPU time of one policy step goes: every kernel of the step, timed by Warp.

    python bench/profile_step.py --device cuda:0 --envs 4096 --steps 10 --out prof_out

The scene is built as for ``bench/env_steps.py``, settled for 50 policy steps of zero actions
(robots standing on the terrain, contacts present: the sanity check of the bench), then
``--steps`` policy steps run eagerly (no graph) under ``wp.timing_begin``: Warp records the GPU
time of every kernel launch, memset and copy. The table sums them by kernel per policy step and
by stage (collision = Newton's CollisionPipeline, solver = MuJoCo Warp and Newton's solver glue,
task = corridorpush's own kernels). Beside it, in the same run, the wall time of the same policy
step replayed as one CUDA graph: their difference is what the graph spends between kernels
(launch gaps of a long chain of small kernels), which no kernel table shows.

``--variant NAME:KEY=VALUE[,...]`` profiles SimConfig variants in the same run (as in the bench).
On a CPU it runs too (the kernel table is then empty: Warp times CUDA activity only).
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import sys
import time

import torch
import warp as wp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from env_steps import parse_variants, sanity  # noqa: E402  (the bench's settle-and-check)
from corridorpush.evaluation.report import write_result_files  # noqa: E402

_HASH = re.compile(r"_[0-9a-f]{6,}$")


def stage_of(name: str) -> str:
    """Stage of a kernel from its name (Warp names kernels after their Python functions)."""
    n = name.lower()
    if any(k in n for k in ("broad_phase", "narrow", "contact", "triangle", "heightfield",
                            "mesh", "gjk", "mpr", "aabb", "reduc", "collide", "pair",
                            "probe_terrain", "box_terrain")):
        return "collision"
    if n.startswith(("memset", "memcpy", "builtin")):
        return "memory"
    return "solver/other"


def kernel_table(results, steps: int) -> list[dict]:
    agg = collections.defaultdict(lambda: [0.0, 0])
    for r in results:
        name = _HASH.sub("", r.name.replace("forward kernel ", ""))
        if r.filter == wp.TIMING_MEMSET:
            name = "memset"
        elif r.filter == wp.TIMING_MEMCPY:
            name = "memcpy"
        agg[name][0] += r.elapsed
        agg[name][1] += 1
    rows = [{"kernel": k, "ms_per_step": v[0] / steps, "launches_per_step": v[1] / steps,
             "stage": stage_of(k)} for k, v in agg.items()]
    return sorted(rows, key=lambda r: -r["ms_per_step"])


def profile(sim, steps: int) -> dict:
    check = sanity(sim)
    act = torch.zeros(sim.num_envs, 12, device=sim.device)
    wp.to_torch(sim.arrays.actions).copy_(act)
    out = {"sanity": check}
    with wp.ScopedDevice(sim.wp_device):
        sim._physics()
        # the same physics as one graph: wall time per policy step
        if sim._use_graph:
            with wp.ScopedCapture(device=sim.wp_device) as cap:
                sim._physics()
            wp.synchronize_device(sim.wp_device)
            t0 = time.perf_counter()
            for _ in range(steps):
                wp.capture_launch(cap.graph)
            wp.synchronize_device(sim.wp_device)
            out["graph_ms_per_step"] = 1000.0 * (time.perf_counter() - t0) / steps
        wp.synchronize_device(sim.wp_device)
        t0 = time.perf_counter()
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMSET | wp.TIMING_MEMCPY)
        for _ in range(steps):
            sim._physics()
        results = wp.timing_end()
        out["eager_ms_per_step"] = 1000.0 * (time.perf_counter() - t0) / steps
    rows = kernel_table(results, steps)
    out["kernels"] = rows
    out["kernel_ms_per_step"] = sum(r["ms_per_step"] for r in rows)
    out["launches_per_step"] = sum(r["launches_per_step"] for r in rows)
    by_stage = collections.defaultdict(float)
    for r in rows:
        by_stage[r["stage"]] += r["ms_per_step"]
    out["stage_ms_per_step"] = dict(by_stage)
    return out


def report(name: str, n: int, p: dict, top: int) -> list[str]:
    lines = [f"## {name}, {n} envs", "",
             f"sanity: mean base height {p['sanity']['mean_base_height']:.3f} m, "
             f"{p['sanity']['contacts_per_env']:.1f} contacts/env, sane {p['sanity']['sane']}",
             f"graph wall {p.get('graph_ms_per_step', float('nan')):.2f} ms, kernels "
             f"{p['kernel_ms_per_step']:.2f} ms in {p['launches_per_step']:.0f} launches, eager "
             f"wall {p['eager_ms_per_step']:.2f} ms a policy step; by stage: "
             + ", ".join(f"{k} {v:.2f}" for k, v in sorted(p["stage_ms_per_step"].items())), "",
             "| kernel | stage | ms / policy step | launches / policy step |", "|---|---|---:|---:|"]
    for r in p["kernels"][:top]:
        lines.append(f"| {r['kernel']} | {r['stage']} | {r['ms_per_step']:.3f} | "
                     f"{r['launches_per_step']:.0f} |")
    return lines + [""]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--envs", type=int, nargs="+", default=[4096])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--terrain", default="mixed", choices=["flat", "rough", "slope", "mixed"])
    p.add_argument("--top", type=int, default=30, help="kernels listed per run")
    p.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[,KEY=VALUE]")
    p.add_argument("--out", default=None, help="folder for profile.json and profile.md")
    args = p.parse_args(argv)
    if args.steps < 1:
        raise SystemExit(f"--steps {args.steps}: must be >= 1")
    wp.config.quiet = True
    import corridorpush as cp
    from corridorpush.config import apply_overrides

    variants = parse_variants(args.variant)
    dev = wp.get_device(args.device)
    lines = [f"# Kernel profile, {dev.name if dev.is_cuda else 'cpu'} ({args.device}), terrain "
             f"{args.terrain}, {args.steps} policy steps, zero actions after 50 settling steps", ""]
    runs = []
    for (vname, overrides), n in ((v, n) for v in variants for n in args.envs):
        cfg = cp.SimConfig()
        cfg.terrain.kind = args.terrain
        apply_overrides(cfg, overrides)
        sim = cp.Sim(cfg, num_envs=n, device=args.device, seed=0, validate_actions=False)
        prof = profile(sim, args.steps)
        runs.append({"variant": vname, "overrides": overrides, "envs": n, **prof})
        block = report(vname, n, prof, args.top)
        print("\n".join(block), flush=True)
        lines += block
        del sim
    write_result_files(args.out, "profile",
                       {"device": dev.name if dev.is_cuda else "cpu", "runs": runs}, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
