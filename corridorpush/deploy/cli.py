"""``corridorpush export`` and ``corridorpush sim2sim`` subcommands.

``corridorpush/cli.py`` adds them with ``add_export_parser(subparsers)`` /
``add_sim2sim_parser(subparsers)`` (each returns its parser and also sets ``func``) and runs
``run_export(args)`` / ``run_sim2sim(args)``; each returns a process exit code (0 = done;
sim2sim: 0 whether or not the mission succeeded, the outcome is in the report). Bad input raises
ValueError.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def add_export_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "export", help="export a trained actor (normaliser folded in) as torch.export, TorchScript "
                       "and ONNX programs + a JSON contract",
        description="Write policy.pt2, policy.pt, policy.onnx and policy.json (the deployment "
                    "contract) for a checkpoint, or for a random-weight actor with --random "
                    "(smoke tests).",
        allow_abbrev=False)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path,
                     help="model_*.pt checkpoint, or a run folder (its model_latest.pt)")
    src.add_argument("--random", action="store_true",
                     help="export a freshly initialised actor and identity-statistics normaliser")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: <run folder>/export, or ./export with --random)")
    p.add_argument("--config", type=Path, default=None,
                   help="config.json with the SimConfig to describe (default: the checkpoint's)")
    p.add_argument("--preset", default="full", choices=("full", "noc", "noa"),
                   help="with --random and no --config: the preset whose contract to write")
    p.add_argument("--formats", nargs="+", default=["pt2", "torchscript", "onnx"],
                   choices=("pt2", "torchscript", "onnx"),
                   help="files to write: policy.pt2 (torch.export), policy.pt (TorchScript), "
                        "policy.onnx (default all three)")
    p.add_argument("--seed", type=int, default=0, help="with --random: torch seed of the weights")
    p.set_defaults(func=run_export)
    return p


def run_export(args) -> int:
    from ..config import load_configs, preset
    from . import export
    cfg = None
    if args.config is not None:
        if not args.config.is_file():
            raise ValueError(f"--config {args.config} is not a file")
        cfg = load_configs(args.config)[0]
    if args.random:
        import torch

        from ..config import TrainConfig
        from ..learn.modules import MLP, EmpiricalNormalization
        cfg = cfg if cfg is not None else preset(args.preset)
        torch.manual_seed(int(args.seed))
        n_obs = 69 * cfg.obs.history_length
        actor = MLP(n_obs, TrainConfig().actor_hidden_dims, 12)
        pol = export.inference_module(actor, EmpiricalNormalization(n_obs))
        out = args.out or Path("export")
        paths = export.export_policy(pol, cfg, out, tuple(args.formats),
                                     source={"random_weights_seed": int(args.seed)})
    else:
        ckpt = args.checkpoint
        out = args.out or ((ckpt if ckpt.is_dir() else ckpt.parent) / "export")
        paths = export.export_checkpoint(ckpt, out, cfg, tuple(args.formats))
    pol = export.load_exported(paths["contract"])     # round trip: fails loudly if inconsistent
    c = pol.contract
    print(f"exported to {Path(out).resolve()}")
    for k, v in paths.items():
        print(f"  {k:12s} {v}")
    print(f"  obs {c.obs_dim} = {c.history_length} x {c.frame_dim} (oldest first), actions "
          f"{c.action_dim} (model order {c.joint_names[0]} ... {c.joint_names[-1]}), "
          f"{c.control_rate_hz:g} Hz, corridor_obs={c.corridor_obs}")
    return 0


def add_sim2sim_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sim2sim", help="run an exported policy on a mission in MuJoCo C (CPU)",
        description="Runs the exported policy through the deployment observation builder on "
                    "robots/go2.xml + box + obstacles in MuJoCo C at 50 Hz with the Sim's PD law; "
                    "reports success, first arrival time and corridor violations.",
        allow_abbrev=False)
    p.add_argument("--policy", type=Path, required=True,
                   help="export folder, policy.json, policy.onnx, policy.pt2 or policy.pt")
    p.add_argument("--mission", required=True, nargs="+",
                   help="mission JSON file(s) or packaged mission name(s)")
    p.add_argument("--backend", default="auto", choices=("auto", "onnx", "pt2", "torchscript"),
                   help="auto: ONNX Runtime if installed, else torch.export, else TorchScript")
    p.add_argument("--episode-s", type=float, default=None,
                   help="horizon [s] (default: each mission's episode_s)")
    p.add_argument("--tolerance", type=float, default=0.25,
                   help="arrival tolerance around the final goal [m] (evaluation default 0.25)")
    p.add_argument("--friction", type=float, default=0.8,
                   help="ground/box/obstacle friction (Sim nominal 0.8)")
    p.add_argument("--noise", action="store_true",
                   help="add the Sim's Table IX observation noise (seed = repeat index)")
    p.add_argument("--repeats", type=int, default=1,
                   help="runs per mission (needs --noise for > 1: the runs are deterministic)")
    p.add_argument("--plot", type=Path, default=None,
                   help="write the Fig.-2 path plot of the first run here (a .png; with several "
                        "missions a folder)")
    p.add_argument("--solver-iterations", type=int, nargs=2, default=None, metavar=("IT", "LS"),
                   help="MuJoCo solver and line-search iteration caps instead of the contract's "
                        "(e.g. 10 10 for converged physics under a policy trained with 2 4)")
    p.add_argument("--out", type=Path, default=None,
                   help="write the report as JSON here (a file; an existing folder gets "
                        "<folder>/sim2sim.json)")
    p.set_defaults(func=run_sim2sim)
    return p


def _concat(outcomes):
    import dataclasses

    from ..evaluation import metrics
    return metrics.Outcomes(**{f.name: np.concatenate([getattr(o, f.name) for o in outcomes])
                               for f in dataclasses.fields(metrics.Outcomes)})


def run_sim2sim(args) -> int:
    from ..evaluation import metrics
    from ..evaluation.missions import load_mission
    from ..evaluation.report import progress_printer
    from .export import load_exported
    from .sim2sim import simulate_mission
    if not 1 <= args.repeats <= 1000:
        raise ValueError(f"--repeats = {args.repeats} is outside the allowed range [1, 1000]")
    if args.repeats > 1 and not args.noise:
        raise ValueError("--repeats > 1 needs --noise (without noise every run is the same)")
    out = args.out
    if out is not None and out.is_dir():     # decided before the runs, not after them
        out = out / "sim2sim.json"
    pol = load_exported(args.policy, backend=args.backend)
    missions = [load_mission(m) for m in args.mission]
    reports, all_out = [], []
    for m in missions:
        runs, outs = [], []
        for rep in range(args.repeats):
            progress = progress_printer(m.name)
            r = simulate_mission(pol, m, episode_s=args.episode_s,
                                 arrival_tolerance=args.tolerance, friction=args.friction,
                                 noise_seed=rep if args.noise else None, progress=progress,
                                 solver_iterations=args.solver_iterations)
            progress.finish()
            o = r.result.outcomes
            t_arr = o.first_arrival_time[0]
            print(f"{m.name}[{rep}]: success={bool(o.success[0])} arrived={bool(o.arrived[0])} "
                  f"time={'-' if t_arr != t_arr else f'{t_arr:.2f} s'} "
                  f"outside={o.violation_time[0]:.2f} s ({int(o.violation_steps[0])} steps) "
                  f"corridors={int(o.max_seq_index[0]) + 1}/{r.result.summary['corridors']} "
                  f"obstacle_contacts={int(o.obstacle_contact_steps[0])} "
                  f"end={r.termination or 'horizon'} "
                  f"policy={r.policy_ms['median']:.3f} ms median [{pol.backend}]")
            rep_d = r.to_dict()
            if args.plot is not None and rep == 0:
                from ..evaluation import plots
                path = args.plot if len(missions) == 1 else args.plot / f"{m.name}_sim2sim.png"
                sc = plots.mission_scene(r.result)
                sc.title = "MuJoCo C sim2sim - " + sc.title
                rep_d["plot"] = str(plots.plot_mission(sc, path))
                print(f"  plot: {rep_d['plot']}")
            runs.append(rep_d)
            outs.append(o)
        summary = metrics.summarize(_concat(outs))
        all_out += outs
        if args.repeats > 1:
            print(f"{m.name}: success {summary['success_rate']:.1f} % over {args.repeats} runs")
        reports.append({"mission": m.name, "summary": summary, "runs": runs})
    total = {**metrics.summarize(_concat(all_out)), "missions": len(missions),
             "repeats": args.repeats, "noise": bool(args.noise), "policy": str(args.policy),
             "backend": pol.backend, "simulator": "mujoco-c"}
    print(f"all: success {total['success_rate']:.1f} %, arrival {total['arrival_rate']:.1f} % "
          f"({total['n']} runs)")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"summary": total, "missions": reports}, indent=2))
        print(f"report: {out}")
    return 0


def main(argv=None) -> int:
    """``corridorpush`` with the exception left to the caller (bad input raises ValueError)."""
    from ..cli import run

    return run(argv)


if __name__ == "__main__":
    from ..cli import main as _main

    raise SystemExit(_main())
