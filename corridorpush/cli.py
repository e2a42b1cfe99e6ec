"""``corridorpush`` command line: train | evaluate | play | export | sim2sim | curve | report |
soup | bench.

Each subcommand lives with its stage (learn/, evaluation/, deploy/); this module only dispatches.
``python -m corridorpush <command> --help`` shows each command's options.
"""

from __future__ import annotations

import argparse
import sys


def _add_bench_parser(sub) -> argparse.ArgumentParser:
    # listed for --help only: ``bench`` hands everything after it to bench/env_steps.py (see
    # _parse); argparse's REMAINDER drops options that come first ("--device ...")
    p = sub.add_parser("bench", help="env-steps/s of the full step vs bare physics "
                                     "(bench/env_steps.py; its options follow)", add_help=False,
                       allow_abbrev=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def _parse(argv: list[str] | None) -> argparse.Namespace:
    """``argv`` (default ``sys.argv[1:]``) parsed; a ``bench`` command keeps every argument
    after ``bench`` for bench/env_steps.py, options first included."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:
        return argparse.Namespace(command="bench", rest=argv[1:], _run=_run_bench)
    return build_parser().parse_args(argv)


def _run_bench(args) -> int:
    """bench/env_steps.py's ``main`` with ``args.rest``; its exit status."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "bench" / "env_steps.py"
    if not script.exists():
        raise SystemExit("bench: bench/env_steps.py is part of the source checkout, not of the "
                         "installed package; run it from a clone")
    spec = importlib.util.spec_from_file_location("corridorpush_bench_env_steps", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    argv0, sys.argv[0] = sys.argv[0], "corridorpush bench"       # its usage line's name
    try:
        rc = module.main(list(args.rest))
    finally:
        sys.argv[0] = argv0
    return int(rc or 0)


def build_parser() -> argparse.ArgumentParser:
    from .deploy.cli import add_export_parser, add_sim2sim_parser, run_export, run_sim2sim
    from .evaluation.cli import (add_curve_parser, add_evaluate_parser, add_play_parser,
                                  add_report_parser, run_curve, run_evaluate, run_play,
                                  run_report)
    from .learn.cli import add_train_parser, run_train
    from .learn.soup import add_soup_parser, run_soup

    parser = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="corridorpush",
        description="Go2 box pushing inside safe corridors: train, evaluate (Table XI), play "
                    "missions, export policies, sim-to-sim in MuJoCo, benchmark.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add, run in ((add_train_parser, run_train), (add_evaluate_parser, run_evaluate),
                     (add_play_parser, run_play), (add_export_parser, run_export),
                     (add_sim2sim_parser, run_sim2sim), (add_curve_parser, run_curve),
                     (add_report_parser, run_report), (add_soup_parser, run_soup),
                     (_add_bench_parser, _run_bench)):
        add(sub).set_defaults(_run=run)
    return parser


def _execute(args: argparse.Namespace) -> int:
    if args.command in ("train", "evaluate", "play", "bench"):     # the commands that build Sims
        from .env import quiet_warp

        quiet_warp()        # Warp's banner and one "Module ... load" line per module: off
    result = args._run(args)
    return result if isinstance(result, int) else 0


def run(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the command; bad input raises ``ValueError`` (for callers and
    tests that want the exception; ``main`` turns it into exit code 2)."""
    return _execute(_parse(argv))


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    try:
        return _execute(args)
    except ValueError as exc:  # bad input: one clear line, exit code 2
        print(f"corridorpush {args.command}: error: {exc}", file=sys.stderr)
        return 2
