"""Env-steps/s of the full corridor-pushing step vs the bare Newton physics of the same scene.

    python bench/env_steps.py --device cuda:0 --envs 1024 4096 8192 --steps 200 --out bench_out

For every env count it first checks that the physics is sane (robots standing on the terrain, no
NaN, foot contacts present); a variant that is not sane gets no speed (its row says why, the
other variants still run, the exit status is 1). Then it times, in the same process and on the
same scene:

* ``full``: ``Sim.step`` with random actions in [-1, 1] (actuation, 4 physics steps, contact
  sensors, gather, corridor geometry, rewards, costs, terminations, resets, resampling,
  observations), captured in one graph;
* ``physics``: only the 4 x [PD torques, collide, SolverMuJoCo step] of the same step, captured in
  one graph, with the same random actions.

env-steps/s = envs x policy steps / s. ``overhead`` = physics rate / full rate - 1 (the task layer's
share). Each timing is repeated ``--repeats`` times; the table reports the median and the spread.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import torch
import warp as wp

from corridorpush.evaluation.report import write_result_files


def sanity(sim, steps: int = 50) -> dict:
    """Zero actions for ``steps`` policy steps: robots must stand, no NaN, feet in contact."""
    sim.reset()
    a = torch.zeros(sim.num_envs, 12, device=sim.device)
    for _ in range(steps):
        sim.step(a)
    wp.synchronize_device(sim.wp_device)
    s = sim.state
    h = (s.base_pos[:, 2] - s.terrain_height).cpu()
    finite = bool(torch.isfinite(s.base_pos).all() and torch.isfinite(s.box_pos).all())
    feet = (s.leg_contact[:, 2::3] > 0.5).float().mean().item()
    standing = (h > 0.2).float().mean().item()
    contacts = int(sim.contacts.rigid_contact_count.numpy()[0]) / sim.num_envs
    out = {"mean_base_height": float(h.mean()), "standing_share": standing,
           "foot_contact_share": feet, "finite": finite, "contacts_per_env": contacts}
    out["sane"] = finite and standing >= 0.9 and feet >= 0.5
    return out


def _actions(sim, random: bool) -> list[torch.Tensor]:
    a = torch.zeros(sim.num_envs, 12, device=sim.device)
    return [a.clone().uniform_(-1.0, 1.0) if random else a.clone() for _ in range(8)]


def time_full(sim, steps: int, random: bool = True) -> float:
    sim.reset()
    acts = _actions(sim, random)
    sim.step(acts[0])
    wp.synchronize_device(sim.wp_device)
    t0 = time.perf_counter()
    for i in range(steps):
        sim.step(acts[i % 8])
    wp.synchronize_device(sim.wp_device)
    return sim.num_envs * steps / (time.perf_counter() - t0)


def time_physics(sim, steps: int, random: bool = True) -> float:
    """Graph of the bare physics of one policy step (no task layer, no sensors, no resets)."""
    sim.reset()
    act = wp.to_torch(sim.arrays.actions)
    with wp.ScopedDevice(sim.wp_device):
        sim._physics()
        graph = None
        if sim._use_graph:
            with wp.ScopedCapture(device=sim.wp_device) as cap:
                sim._physics()
            graph = cap.graph
        acts = _actions(sim, random)
        wp.synchronize_device(sim.wp_device)
        t0 = time.perf_counter()
        for i in range(steps):
            act.copy_(acts[i % 8])
            sim._warp_waits_torch()  # the graph reads the actions torch just wrote
            if graph is not None:
                wp.capture_launch(graph)
            else:
                sim._physics()
        wp.synchronize_device(sim.wp_device)
    return sim.num_envs * steps / (time.perf_counter() - t0)


def time_split(sim, steps: int) -> dict:
    """Milliseconds per policy step of each stage, each captured in its own graph and timed
    alone from a standing start (zero actions): collision (4 x collide), solver (4 x
    SolverMuJoCo step), contact sensors, gather, task layer (geometry, rewards, costs, terminations,
    resampling, observations). Their sum vs the full step shows what the step costs.

    The stages are timed on a settled scene (50 policy steps of zero actions after a reset):
    right after a reset the robots are still in the air above the terrain and the collision
    stage has little to do."""
    sim.reset()
    zero = torch.zeros(sim.num_envs, 12, device=sim.device)
    for _ in range(50):
        sim.step(zero)
    cfg, s0, s1 = sim.cfg, sim._s0, sim._s1

    def collide():
        for _ in range(cfg.decimation):
            sim._collide(s0)

    def solve():
        for i in range(cfg.decimation):
            src, dst = (s0, s1) if i % 2 == 0 else (s1, s0)
            sim.solver.step(src, dst, sim.control, sim.contacts, cfg.dt,
                            observables=sim._observables)
        if cfg.decimation % 2 == 1:
            s0.assign(s1)

    def task():
        sim.task.compute(sim.arrays)
        sim.task.resample(sim.arrays)
        sim.task.observe(sim.arrays)

    out = {}
    with wp.ScopedDevice(sim.wp_device):
        for name, fn in (("collide", collide), ("solver", solve), ("sensors", sim._sense),
                         ("gather", sim._gather), ("task", task)):
            fn()
            graph = None
            if sim._use_graph:
                with wp.ScopedCapture(device=sim.wp_device) as cap:
                    fn()
                graph = cap.graph
            wp.synchronize_device(sim.wp_device)
            t0 = time.perf_counter()
            for _ in range(steps):
                wp.capture_launch(graph) if graph is not None else fn()
            wp.synchronize_device(sim.wp_device)
            out[name] = 1000.0 * (time.perf_counter() - t0) / steps
    return out


def parse_variants(specs: list[str]) -> list[tuple[str, list[str]]]:
    """``NAME:KEY=VALUE[,KEY=VALUE]`` specs -> [(name, overrides)], the defaults first."""
    variants = [("default", [])]
    for spec in specs:
        name, _, kv = spec.partition(":")
        if not name or not kv:
            raise SystemExit(f"--variant {spec!r}: expected NAME:KEY=VALUE[,KEY=VALUE]")
        variants.append((name, kv.split(",")))
    return variants


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--envs", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--min-time-s", type=float, default=0.0,
                   help="lengthen each timing to at least this many seconds: the policy steps of "
                        "a row are max(--steps, what a first timing says this takes); short "
                        "windows on a fast GPU (40 steps at 1024 envs: 0.2 s) spread by 10 %%")
    p.add_argument("--terrain", default="mixed", choices=["flat", "rough", "slope", "mixed"])
    p.add_argument("--out", default=None, help="folder for results.json and results.md")
    p.add_argument("--split", action="store_true",
                   help="also time collision, solver, gather and task layer apart (ms per step)")
    p.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[,KEY=VALUE]",
                   help="a SimConfig variant timed in the same run, e.g. "
                        "'coarse:terrain.resolution=0.4' or 'fewiter:solver_iterations=2,"
                        "solver_ls_iterations=4' (repeatable; the defaults always run first)")
    args = p.parse_args(argv)
    if not (args.steps >= 1 and args.repeats >= 1):
        p.error(f"--steps {args.steps} and --repeats {args.repeats}: allowed range [1, inf)")
    if not (0.0 <= args.min_time_s <= 600.0):
        p.error(f"--min-time-s {args.min_time_s}: allowed range [0, 600]")
    from corridorpush.env import quiet_warp
    quiet_warp()
    import corridorpush as cp
    from corridorpush.config import apply_overrides

    variants = parse_variants(args.variant)
    rows, failed = [], False
    for (vname, overrides), n in ((v, n) for v in variants for n in args.envs):
        cfg = cp.SimConfig()
        cfg.terrain.kind = args.terrain
        apply_overrides(cfg, overrides)
        t0 = time.perf_counter()
        sim = cp.Sim(cfg, num_envs=n, device=args.device, seed=0, validate_actions=False)
        build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        check = sanity(sim)
        warm_s = time.perf_counter() - t0
        if not check["sane"]:
            # no speed is reported for a variant whose physics is not sane; the others still run
            print(f"{vname:10s} envs {n:6d}  physics not sane, no speed reported: {check}",
                  flush=True)
            rows.append({"variant": vname, "overrides": overrides, "envs": n, **check})
            failed = True
            del sim
            continue
        steps = args.steps
        if args.min_time_s > 0.0:   # a first timing (also a warm-up) sizes the row's windows
            rate = time_full(sim, args.steps, True)
            steps = max(args.steps, math.ceil(args.min_time_s * rate / n))
        # random actions: the realistic rate (robots stumble, fall and are reset)
        full = [time_full(sim, steps, True) for _ in range(args.repeats)]
        # zero actions from the same standing start for both: the overhead of the task layer
        full0 = [time_full(sim, steps, False) for _ in range(args.repeats)]
        phys0 = [time_physics(sim, steps, False) for _ in range(args.repeats)]
        med = statistics.median
        row = {"variant": vname, "overrides": overrides, "envs": n, "steps": steps,
               "full": med(full), "full_all": full, "full_zero": med(full0),
               "full_zero_all": full0, "physics": med(phys0), "physics_all": phys0,
               "overhead": med(phys0) / med(full0) - 1.0,
               "build_s": build_s, "sanity_s": warm_s, **check}
        if args.split:
            row["split_ms"] = time_split(sim, args.steps)
            print("  ms per policy step: " + ", ".join(f"{k} {v:.2f}"
                                                     for k, v in row["split_ms"].items()),
                  flush=True)
        rows.append(row)
        print(f"{vname:10s} envs {n:6d}  full(random) {row['full']:12,.0f}  full(zero) {row['full_zero']:12,.0f}"
              f"  physics(zero) {row['physics']:12,.0f}  overhead {100 * row['overhead']:5.1f} %  "
              f"(build {build_s:.0f} s, first steps {warm_s:.0f} s, height "
              f"{check['mean_base_height']:.3f} m, {check['contacts_per_env']:.1f} contacts/env)",
              flush=True)
        del sim
    dev = wp.get_device(args.device)
    name = dev.name if dev.is_cuda else "cpu"
    window = (f"at least {args.steps} policy steps and {args.min_time_s:g} s a timing"
              if args.min_time_s > 0 else f"{args.steps} policy steps a timing")
    lines = [f"Device: {name} ({args.device}), terrain {args.terrain}, {window}, "
             f"{args.repeats} repeats (median, range).", "",
             "| variant | envs | full step, random actions | full step, zero actions | "
             "bare physics, zero actions | task-layer overhead | steps a timing |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    rng = lambda v: f"{statistics.median(v):,.0f} ({min(v):,.0f}-{max(v):,.0f})"  # noqa: E731
    for r in rows:
        if not r["sane"]:
            lines.append(f"| {r['variant']} | {r['envs']} | not sane: "
                         f"standing {r['standing_share']:.2f}, feet {r['foot_contact_share']:.2f}, "
                         f"finite {r['finite']} | | | | |")
            continue
        lines.append(f"| {r['variant']} | {r['envs']} | {rng(r['full_all'])} | {rng(r['full_zero_all'])} | "
                     f"{rng(r['physics_all'])} | {100 * r['overhead']:.1f} % | {r['steps']} |")
    print("\n".join(lines))
    write_result_files(args.out, "env_steps",
                       {"device": name, "terrain": args.terrain, "rows": rows}, lines)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
