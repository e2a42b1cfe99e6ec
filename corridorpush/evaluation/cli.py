"""``corridorpush evaluate`` (Table XI) and ``corridorpush play`` (missions): parsers and runners.

The top-level ``corridorpush/cli.py`` registers these with ``add_evaluate_parser(subparsers)`` /
``add_play_parser(subparsers)``; each parser's default ``func`` is its ``run_*``.
``python -m corridorpush.evaluation.cli evaluate ...`` runs the same command line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..config import apply_overrides, preset
from . import harness, metrics, missions, plots, protocol, report, usd


def _policy_args(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=False)
    src.add_argument("--checkpoint", nargs="+", metavar="[NAME=]PATH",
                     help="training checkpoint(s): model_*.pt or a run folder (its "
                          "model_latest.pt), or an export (its folder, policy.pt2, policy.pt or "
                          "policy.onnx: run as deployed); NAME labels the table column (default: "
                          "the pretrained policy shipped in the package, "
                          "corridorpush/policies/full.pt)")
    src.add_argument("--policy", choices=("zero", "random", "scripted"),
                     help="a built-in policy instead of a checkpoint")
    p.add_argument("--preset", nargs="+", default=["full"], choices=("full", "noc", "noa"),
                   help="config preset(s): with --policy one model per preset; with --checkpoint "
                        "the config used where no config.json sits beside the checkpoint (one "
                        "for all, or one per checkpoint)")
    p.add_argument("--override", nargs="*", default=[], metavar="KEY=VALUE",
                   help="SimConfig overrides applied last, e.g. terrain.kind=flat")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-s", type=float, default=None,
                   help="episode length [s] (default: the config's, 20 s)")
    p.add_argument("--arrival-tolerance", type=float, default=0.25,
                   help="box within this distance of the final goal counts as arrived [m]")
    p.add_argument("--out", required=True, help="output folder")


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("evaluate", help="Table XI evaluation (section IV-A.2)",
                              description=__doc__, allow_abbrev=False)
    _policy_args(p)
    p.add_argument("--trials", type=int, default=216, help="trials per (size, level) cell")
    p.add_argument("--sizes", nargs="+", type=float, default=[0.3, 0.4, 0.5],
                   help="corridor growth Size [m]")
    p.add_argument("--levels", nargs="+", type=int, default=[1, 2], choices=(1, 2))
    p.add_argument("--terrain", default="mixed", choices=("flat", "rough", "slope", "mixed"))
    p.add_argument("--plot", action="store_true", help="write Fig.-2-style PNGs per trial")
    p.add_argument("--plot-per-cell", type=int, default=2, help="trials plotted per cell")
    p.add_argument("--compare-paper", action="store_true",
                   help="print the paper's Table XI numbers beside ours")
    p.set_defaults(func=run_evaluate)
    return p


def add_play_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("play", help="run missions (obstacle maps, planned corridors)",
                              description=__doc__, allow_abbrev=False)
    _policy_args(p)
    p.add_argument("--mission", nargs="+", required=True,
                   help="mission file(s) or packaged mission name(s); 'all' = every packaged one")
    p.add_argument("--repeats", type=int, default=1, help="envs per mission")
    p.add_argument("--usd", action="store_true", help="write a USD recording of run 0")
    p.add_argument("--video", action="store_true",
                   help="write a top-down GIF of run 0 (matplotlib + Pillow; no 3D renderer)")
    p.set_defaults(func=run_play)
    return p


def _models(args, num_envs: int, cfg_of) -> list[tuple[str, object, object]]:
    """(name, policy, SimConfig) per model from --checkpoint / --policy and --preset."""
    out = []
    if not args.checkpoint and not args.policy:
        from ..learn.checkpoint import pretrained_path

        try:
            shipped = pretrained_path("full")
        except FileNotFoundError as e:
            raise ValueError(f"no --checkpoint or --policy given and {e}; pass --checkpoint "
                             "PATH or --policy zero|random|scripted") from None
        args.checkpoint = [f"pretrained={shipped}"]
    if args.checkpoint:
        if len(args.preset) not in (1, len(args.checkpoint)):
            raise ValueError(f"--preset needs 1 or {len(args.checkpoint)} values (one per "
                             f"checkpoint), got {len(args.preset)}")
        for i, spec in enumerate(args.checkpoint):
            name, _, path = spec.rpartition("=")
            pre = args.preset[i if len(args.preset) > 1 else 0]
            if not name:  # the preset when one is given per checkpoint, else the file name
                name = pre if len(args.preset) == len(args.checkpoint) > 1 else Path(path).stem
            if name in [m[0] for m in out]:
                name = f"{name}_{i}"
            base = harness.checkpoint_config(path) or pre
            out.append((name, harness.checkpoint_policy(path, args.device), cfg_of(base)))
    else:
        for pre in args.preset:
            out.append((pre, harness.make_policy(args.policy, num_envs, args.device, args.seed),
                        cfg_of(pre)))
    return out


def run_evaluate(args) -> dict:
    """Evaluate every model on all cells; write table.md, results.json (and plots)."""
    out = Path(args.out)
    protocol.check_trials(args.trials)              # before anything is loaded or printed
    _check_horizon_args(args)
    n = len(args.sizes) * len(args.levels) * int(args.trials)

    def cfg_of(base):
        return apply_overrides(harness.eval_config(base, args.terrain), args.override).validate()

    results = {}
    for name, policy, cfg in _models(args, n, cfg_of):
        print(f"evaluating {name}: {n} envs ({args.trials} trials x {len(args.sizes)} sizes x "
              f"{len(args.levels)} levels)", file=sys.stderr)
        results[name] = harness.evaluate(
            policy, cfg, args.sizes, args.levels, args.trials, args.device, args.seed,
            arrival_tolerance=args.arrival_tolerance, episode_s=args.episode_s,
            progress=report.progress_printer())
    meta = {"command": "evaluate", "policy": args.policy, "checkpoint": args.checkpoint,
            "preset": args.preset, "override": args.override}
    paths = report.write_reports(out, results, args.compare_paper, meta)
    print(paths["table"].read_text())
    if args.plot:
        paths["plots"] = _plot_trials(out / "plots", results, args.plot_per_cell)
    return {"paths": paths, "results": results}


def _plot_trials(folder: Path, results: dict, per_cell: int) -> list[Path]:
    written, grid = [], []
    for name, res in results.items():
        for c in range(len(res.cells)):
            for i in np.nonzero(res.trials.cell == c)[0][:max(0, per_cell)]:
                sc = plots.trial_scene(res, int(i))
                sc.title = f"{name} | {sc.title}"
                written.append(plots.plot_trial(sc, folder / f"{name}_trial{int(i):05d}.png"))
                grid.append(sc)
    if grid:
        written.append(plots.plot_grid(grid, folder / "summary.png",
                                       ncols=max(1, len(results[next(iter(results))].cells))))
    return written


def _check_horizon_args(args) -> None:
    """--arrival-tolerance, --episode-s (and --repeats) checked before a policy is loaded, a
    folder made or a line printed."""
    metrics.check_arrival_tolerance(args.arrival_tolerance)
    if args.episode_s is not None:
        harness.check_episode_s(args.episode_s, preset("full").policy_dt)
    if hasattr(args, "repeats"):     # play only
        missions.check_repeats(args.repeats)


def run_play(args) -> dict:
    """Run each mission; write <name>_result.json, <name>.png, missions.md (+ USD / GIF)."""
    _check_horizon_args(args)
    if args.usd:
        usd.require_usd()
    names = list(missions.packaged_missions()) if args.mission == ["all"] else args.mission
    ms = [missions.load_mission(x) for x in names]

    def cfg_of(base):
        return apply_overrides(preset(base) if isinstance(base, str) else base, args.override)

    models = _models(args, int(args.repeats), cfg_of)   # missions and policies load first:
    out = Path(args.out)                                 # a bad name makes no folder
    out.mkdir(parents=True, exist_ok=True)
    rows, files, scenes = [], {}, []
    for name, policy, cfg in models:
        for m in ms:
            print(f"mission {m.name} with {name}", file=sys.stderr)
            res = missions.run_mission(m, policy, cfg, args.device, args.seed, args.repeats,
                                       args.arrival_tolerance, args.episode_s)
            tag = f"{m.name}_{name}"
            (out / f"{tag}_result.json").write_text(
                json.dumps(report._py({"model": name, **res.to_dict()}), indent=1))
            sc = plots.mission_scene(res)
            files[tag] = {"json": out / f"{tag}_result.json",
                          "png": plots.plot_mission(sc, out / f"{tag}.png")}
            scenes.append(sc)
            if args.usd:
                files[tag]["usd"] = usd.write_usd(
                    out / f"{tag}.usda", res.trajectories, 0, res.plan.corridors,
                    res.plan.local_goals, m.goal, m.obstacles, m.box_size)
            if args.video:
                files[tag]["video"] = plots.animate_topdown(sc, out / f"{tag}.gif")
            rows.append((m.name, name, res.summary))
    table = report.mission_table(rows)
    (out / "missions.md").write_text(table)
    files["summary_png"] = plots.plot_grid(scenes, out / "missions_summary.png")
    print(table)
    return {"paths": files, "rows": rows}


def add_curve_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("curve", help="plot success and arrival vs training minutes from a run's "
                                     "progress.csv", allow_abbrev=False)
    p.add_argument("run", help="run folder (its progress.csv) or a progress.csv file")
    p.add_argument("--out", default=None, help="PNG path (default: <run>/learning_curve.png)")
    p.add_argument("--window", type=int, default=20, help="iterations per moving mean")
    p.add_argument("--title", default="")
    p.set_defaults(func=run_curve)
    return p


def run_curve(args) -> Path:
    src = Path(args.run)
    csv_path = src / "progress.csv" if src.is_dir() else src
    if not csv_path.is_file():
        raise ValueError(f"run = {args.run!r}: no progress.csv there")
    out = Path(args.out) if args.out else csv_path.parent / "learning_curve.png"
    path = plots.plot_learning_curve(csv_path, out, args.window, args.title)
    print(f"wrote {path}")
    return path


def add_report_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("report", help="Table XI and its breakdowns again from a saved "
                                      "results.json(.gz), without re-running", allow_abbrev=False)
    p.add_argument("results", nargs="+",
                   help="results.json(.gz) of `corridorpush evaluate` or its --out folder; "
                        "several: their models side by side (names must differ), paired "
                        "against the first where the trials are the same")
    p.add_argument("--models", nargs="+", default=None, metavar="NAME",
                   help="only these models, in this order (the first is the paired reference)")
    p.add_argument("--out", default=None,
                   help="Markdown file to write (default: print only)")
    p.add_argument("--compare-paper", action="store_true",
                   help="print the paper's Table XI numbers beside ours")
    p.set_defaults(func=run_report)
    return p


def merged_results(paths, names=None) -> dict:
    """The models of several saved evaluations (``report.load_results``) in one dict, those of
    ``names`` only and in that order when given; a model name in two files, or a name that no
    file holds, is refused."""
    models, where = {}, {}
    for path in paths:
        for name, res in report.load_results(path).items():
            if name in models:
                raise ValueError(f"results: model {name!r} is in both {where[name]} and {path} "
                                 "(name the models apart when evaluating: --checkpoint "
                                 "NAME=PATH)")
            models[name], where[name] = res, path
    if names is None:
        return models
    missing = [n for n in names if n not in models]
    if missing or len(set(names)) != len(names):
        raise ValueError(f"--models = {list(names)}: each name once, from {sorted(models)}")
    return {n: models[n] for n in names}


def run_report(args) -> str:
    """``report.table_text`` (Table XI and the goal-angle, distance, box-size and push-stance
    breakdowns, and the paired table of several models) of saved evaluations; printed, and
    written to ``--out`` when given."""
    text = report.table_text(merged_results(args.results, args.models), args.compare_paper)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    print(text)
    return text


def main(argv=None) -> int:
    """The ``corridorpush`` command line (``python -m corridorpush.evaluation.cli ...``)."""
    from ..cli import main as _main

    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
