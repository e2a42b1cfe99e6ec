"""``corridorpush train``: the command-line front of the learner.

The top-level dispatcher calls :func:`add_train_parser` and then ``args.func(args)``
(= :func:`run_train`); ``python -m corridorpush.learn.cli train ...`` runs it alone.

Under ``torchrun`` (``WORLD_SIZE`` > 1) it trains across the ranks
(:mod:`corridorpush.learn.distributed`): one env of ``--num-envs`` envs per rank, seeded
``seed + rank``, on ``cuda:LOCAL_RANK`` (NCCL) or the CPU (``--device cpu``: gloo); rank 0 alone
prints, logs and writes checkpoints.

Examples::

    corridorpush train --num-envs 4096 --max-iterations 1500 --run-dir runs/full
    corridorpush train --preset noc --set train.constraint_method=both --set sim.terrain.kind=flat
    corridorpush train --resume runs/full --time-limit-s 540      # continue up to 1500 in total
    corridorpush train --resume runs/full --clock-limit-s 1800    # until 30 minutes of its clock
    corridorpush train --config-from corridorpush/policies/full.pt   # the shipped config, from scratch
    corridorpush train --task toy --num-envs 256 --max-iterations 50 --device cpu
    torchrun --nproc-per-node 4 -m corridorpush train --num-envs 4096 --run-dir runs/full4
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import torch

from ..config import PRESETS, SimConfig, TrainConfig, apply_overrides, preset
from . import checkpoint as ckpt_io
from . import distributed
from .runner import OnPolicyRunner
from .toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig

TASKS = ("push", "toy")


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` sub-command to an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser(
        "train", allow_abbrev=False, help="train a policy with constrained PPO (NP3O / CaT)",
        description="Train the box-pushing policy (or the toy task) with PPO + NP3O / "
                    "Constraints-as-Terminations. Writes config.json, model_<it>.pt, "
                    "model_latest.pt, progress.csv and TensorBoard events to the run folder.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:" + __doc__.split("Examples::")[1])
    p.add_argument("--task", choices=TASKS, default=None,
                   help="push: the Go2 box-pushing Sim; toy: point mass in a corridor "
                        "(default: push, or the resumed run's task)")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="SimConfig preset (Full / NoC / NoA ablations); push only (default: full)")
    p.add_argument("--num-envs", type=int, default=None,
                   help="parallel envs (per rank under torchrun; default: the config's, 4096 "
                        "for push, 256 for toy)")
    p.add_argument("--device", default=None, help="torch/Warp device (default: cuda:0 if "
                   "available, else cpu; under torchrun cuda:LOCAL_RANK, or cpu with gloo)")
    p.add_argument("--max-iterations", type=int, default=None,
                   help="total learning iterations (train.max_iterations, Table-X default "
                        "1500); a resumed run trains until this total")
    p.add_argument("--run-dir", default=None,
                   help="run folder (default: runs/<task>_<date-time>, or the resumed one)")
    p.add_argument("--resume", default=None, metavar="PATH_OR_RUN_DIR",
                   help="continue from a checkpoint file or a run folder's model_latest.pt; a "
                        "policy-only file (the shipped corridorpush/policies/full.pt) warm-starts "
                        "the networks with a fresh optimizer, envs and curriculum")
    p.add_argument("--config-from", default=None, metavar="PATH_OR_RUN_DIR",
                   help="train from scratch with the config (task, sim, train) stored in this "
                        "checkpoint file or run folder, none of its weights; --set, --num-envs, "
                        "--seed and --max-iterations apply on top (e.g. the shipped "
                        "corridorpush/policies/full.pt: the config that trained it)")
    p.add_argument("--seed", type=int, default=None, help="train.seed (also seeds the env)")
    p.add_argument("--set", action="append", default=[], dest="overrides",
                   metavar="KEY=VALUE",
                   help="config override, repeatable: sim.<field>=..., train.<field>=..., "
                        "toy.<field>=... (values parsed as JSON)")
    p.add_argument("--time-limit-s", type=float, default=None,
                   help="stop cleanly with a checkpoint before this wall time [s], counted from "
                        "the command's start (building the Sim, compiling and loading a "
                        "checkpoint included)")
    p.add_argument("--clock-limit-s", type=float, default=None,
                   help="stop cleanly with a checkpoint where one more iteration like the last "
                        "would take the run's training clock past this [s]: collection and "
                        "update time summed over all its resumes (progress.csv's wall_time), "
                        "so a run split over several commands stops at the same minute of its "
                        "clock; a run already there does nothing")
    p.add_argument("--log-interval", type=int, default=1,
                   help="print a progress line every this many iterations (default: 1)")
    p.add_argument("--no-tensorboard", action="store_true", help="do not write TensorBoard logs")
    p.set_defaults(func=run_train)
    return p


def _split_overrides(items: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {"sim": [], "train": [], "toy": []}
    for item in items:
        head, _, rest = item.partition(".")
        if head not in out or not rest:
            raise ValueError(f"--set {item!r}: keys start with sim., train. or toy. "
                             "(e.g. train.learning_rate=5e-4)")
        out[head].append(rest)
    return out


def _checkpoint_configs(path, task_arg: str | None, option: str):
    """(checkpoint path, checkpoint dict, task, sim_cfg | None, train_cfg, toy_cfg | None,
    preset name | None) stored in the checkpoint file or run folder given to ``option``."""
    ck_path = ckpt_io.resolve_checkpoint(path)
    ck = ckpt_io.read_checkpoint(ck_path)
    conf = ck["configs"]
    extra = conf.get("extra") or {}
    task = extra.get("task", "push")
    if task_arg is not None and task_arg != task:
        raise ValueError(f"--task {task_arg} but the checkpoint {ck_path} given to {option} is "
                         f"a {task} run")
    train = TrainConfig.from_dict(conf["train"])
    sim = SimConfig.from_dict(conf["sim"]) if conf.get("sim") else None
    toy = ToyConfig(**{k: tuple(v) if isinstance(v, list) else v
                       for k, v in extra["toy"].items()}) if task == "toy" else None
    return ck_path, ck, task, sim, train, toy, extra.get("preset")


def _configs(args):
    """(task, sim_cfg | None, train_cfg, toy_cfg | None, checkpoint path | None, whether that
    checkpoint is a policy-only file, preset name | None)."""
    ck_path, policy_only = None, False
    config_from = args.config_from
    if config_from is not None and args.resume is not None:
        raise ValueError("--config-from and --resume exclude each other: --resume continues "
                         "(or warm-starts) from the checkpoint's config and weights, "
                         "--config-from takes its config alone and starts from scratch")
    if args.resume is not None or config_from is not None:
        option, source = (("--resume", args.resume) if args.resume is not None
                          else ("--config-from", config_from))
        path, ck, task, sim, train, toy, preset_name = _checkpoint_configs(source, args.task,
                                                                           option)
        if args.preset is not None and preset_name is not None and args.preset != preset_name:
            raise ValueError(f"--preset {args.preset} but the checkpoint {path} given to "
                             f"{option} is a {preset_name} run (its config holds the preset's "
                             "fields: leave --preset out)")
        if args.resume is not None:
            ck_path, policy_only = path, bool(ck.get("policy_only"))
        preset_name = preset_name or (args.preset if task == "push" else None)
    else:
        task = args.task or "push"
        preset_name = (args.preset or "full") if task == "push" else None
        train = TrainConfig()
        sim = preset(preset_name) if task == "push" else None
        toy = ToyConfig() if task == "toy" else None
        if task == "toy":
            train.cat_p_max = TOY_CAT_P_MAX
    ov = _split_overrides(args.overrides)
    for name, cfg in (("sim", sim), ("toy", toy)):
        if ov[name] and cfg is None:
            raise ValueError(f"--set {name}.* does not apply to --task {task}")
        if cfg is not None:
            apply_overrides(cfg, ov[name])
    apply_overrides(train, ov["train"])
    if args.num_envs is not None:
        if args.num_envs < 1:
            raise ValueError(f"--num-envs {args.num_envs}; allowed range [1, inf)")
        if sim is not None:
            sim.num_envs = args.num_envs
        if toy is not None:
            toy = dataclasses.replace(toy, num_envs=args.num_envs)
    if args.seed is not None:
        train.seed = args.seed
    if args.max_iterations is not None:
        train.max_iterations = args.max_iterations
    if sim is not None:
        sim.validate()
    if toy is not None:
        toy.validate()
    return task, sim, train, toy, ck_path, policy_only, preset_name


def run_train(args: argparse.Namespace) -> int:
    """Run ``corridorpush train``; returns the process exit code (2 on bad input). Under
    torchrun (``WORLD_SIZE`` > 1) every rank runs this and joins the process group."""
    ctx = None
    t_start = time.perf_counter()
    try:
        task, sim, train, toy, ck_path, policy_only, preset_name = _configs(args)
        for flag, lim in (("--time-limit-s", args.time_limit_s),
                          ("--clock-limit-s", args.clock_limit_s)):
            if lim is not None and not lim > 0:
                raise ValueError(f"{flag} {lim}; allowed range (0, inf)")
        if distributed.world_size_from_env() > 1:
            ctx = distributed.init_from_env(args.device)
            device = str(ctx.device)
        else:
            device = args.device or ("cuda:0" if torch.cuda.is_available() else "cpu")
        rank = ctx.rank if ctx is not None else 0
        main_rank = distributed.is_main(ctx)
        say = (lambda msg: print(msg, flush=True)) if main_rank else (lambda msg: None)
        if args.run_dir is not None:
            run_dir = Path(args.run_dir)
        elif ck_path is not None and not policy_only:
            run_dir = ck_path.parent      # a policy file (a shipped one) starts a new run folder
        else:
            run_dir = Path("runs") / f"{task}_{time.strftime('%Y%m%d-%H%M%S')}"
            if ctx is not None:       # the clocks of the ranks may read different seconds
                run_dir = Path(ctx.broadcast_object(str(run_dir)))
        env_seed = train.seed + rank
        if task == "toy":
            env = PointMassCorridor(toy, device=device, seed=env_seed)
        else:
            from corridorpush.sim import Sim   # lazy: Warp/Newton start-up only when needed
            # validate_actions=False: no host sync per step; non-finite actions are zeroed by
            # the Sim and counted in info, and the learner's NaN checks see them
            env = Sim(sim, num_envs=sim.num_envs, device=device, seed=env_seed,
                      validate_actions=False)
            if ctx is not None:
                distributed.sync_curriculum_share(env, ctx)
        extra = {"task": task, "preset": preset_name,      # None for the toy task
                 "toy": toy.to_dict() if toy is not None else None}
        runner = OnPolicyRunner(env, train, run_dir, sim_cfg=sim, extra_config=extra,
                                log_interval=args.log_interval,
                                tensorboard=not args.no_tensorboard, dist=ctx)
        if ck_path is not None:
            runner.load(ck_path)
            say(f"resumed {ck_path} at iteration {runner.iteration}")
        remaining = train.max_iterations - runner.iteration
        if remaining <= 0:
            say(f"nothing to do: iteration {runner.iteration} >= train.max_iterations "
                f"{train.max_iterations}")
            return 0
        if args.clock_limit_s is not None and runner.wall_time >= args.clock_limit_s:
            say(f"nothing to do: the run's clock {runner.wall_time:.1f} s >= --clock-limit-s "
                f"{args.clock_limit_s:g}")
            return 0
        ranks = f" x {ctx.world_size} ranks ({ctx.backend})" if ctx is not None else ""
        update = "CUDA-graph update" if runner.alg.graph_update and device.startswith("cuda") \
            else "static-step update" if runner.alg.graph_update else "eager update"
        if runner.static is not None:
            update += (", CUDA-graph rollout" if device.startswith("cuda")
                       else ", static-step rollout")
        say(f"training {task} ({env.num_envs} envs{ranks}, {device}, "
            f"{train.constraint_method}, {update}) for {remaining} iterations into {run_dir}")
        limit = None
        if args.time_limit_s is not None:  # what is left after the start-up
            limit = max(args.time_limit_s - (time.perf_counter() - t_start), 1e-3)
        runner.learn(remaining, time_limit_s=limit, clock_limit_s=args.clock_limit_s)
        say(f"stopped at iteration {runner.iteration}/{train.max_iterations}; checkpoint "
            f"{run_dir / ckpt_io.LATEST}")
        return 0
    except (ValueError, FileNotFoundError) as e:
        print(f"corridorpush train: error: {e}", file=sys.stderr, flush=True)
        return 2
    finally:
        distributed.shutdown(ctx)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "train":
        argv = ["train", *argv]
    parser = argparse.ArgumentParser(allow_abbrev=False, prog="corridorpush")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
