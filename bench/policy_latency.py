"""Per-step CPU latency of the exported policy: one observation (1, 690) -> (1, 12) actions.

Backends: ONNX Runtime (if installed), torch.export (if exported) and TorchScript, all
single-threaded by default (what a 50 Hz loop on the robot's CPU runs), plus the NumPy
observation builder (raw measurement -> 690 values). Before timing, the backends must agree with
each other on random inputs (a wrong export fails the benchmark instead of reporting a speed).

    python bench/policy_latency.py                      # random-weight actor, exported to a temp dir
    python bench/policy_latency.py --policy runs/x/export --iters 5000 --json latency.json
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def time_calls(fn, x, iters: int, warmup: int) -> dict:
    """Median / p99 / mean [ms] of ``fn(x)`` over ``iters`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn(x)
    t = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter()
        fn(x)
        t[i] = time.perf_counter() - t0
    ms = 1e3 * t
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "mean_ms": float(ms.mean()), "iters": iters}


def random_export(out: Path) -> Path:
    import torch

    from corridorpush.config import SimConfig
    from corridorpush.deploy.export import export_policy, inference_module
    from corridorpush.learn.modules import MLP, EmpiricalNormalization
    torch.manual_seed(0)
    norm = EmpiricalNormalization(690)
    norm.update(torch.randn(256, 690))
    export_policy(inference_module(MLP(690, (512, 256, 128), 12), norm), SimConfig(), out)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=None, help="export folder (default: random)")
    ap.add_argument("--iters", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1, help="intra-op threads of each backend")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    if args.iters < 10 or args.warmup < 0 or args.threads < 1:
        raise ValueError("--iters must be >= 10, --warmup >= 0, --threads >= 1")
    import torch
    torch.set_num_threads(args.threads)
    from corridorpush.deploy.export import load_exported
    from corridorpush.deploy.obs_builder import ObservationBuilder, RawMeasurement

    tmp = None
    path = args.policy
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = random_export(Path(tmp.name))
    pols = {"torchscript": load_exported(path, "torchscript", args.threads)}
    try:
        pols["onnx"] = load_exported(path, "onnx", args.threads)
    except (ImportError, ValueError) as e:
        print(f"onnx: skipped ({e})")
    try:
        pols["pt2"] = load_exported(path, "pt2", args.threads)
    except ValueError as e:
        print(f"pt2: skipped ({e})")
    contract = pols["torchscript"].contract
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(64, contract.obs_dim)).astype(np.float32)
    ref = pols["torchscript"](xs)
    for name, p in pols.items():
        err = float(np.abs(p(xs) - ref).max())
        if not err < 1e-4:
            raise SystemExit(f"{name} disagrees with torchscript by {err:.2e} on random inputs")
    results = {"cpu": cpu_name(), "threads": args.threads, "python": platform.python_version(),
               "torch": torch.__version__, "backends": {}}
    try:
        import onnxruntime
        results["onnxruntime"] = onnxruntime.__version__
    except ImportError:
        pass
    x = xs[0]
    for name, p in pols.items():
        results["backends"][name] = time_calls(p, x, args.iters, args.warmup)
    b = ObservationBuilder(contract)
    b.reset()
    yaw = 0.3
    raw = RawMeasurement(imu_quat=np.array([np.cos(yaw / 2), 0.01, -0.02, np.sin(yaw / 2)]),
                         imu_gyro=rng.normal(size=3), joint_pos=np.asarray(contract.default_joint_pos),
                         joint_vel=rng.normal(size=12), robot_pos=np.zeros(2),
                         box_pos=np.array([0.8, 0.1]),
                         corridor=np.array([[-1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [-1.0, 1.0]]),
                         goal=np.array([2.5, 0.0]))
    results["backends"]["obs_builder"] = time_calls(b.build, raw, args.iters, args.warmup)
    print(f"CPU: {results['cpu']}, {args.threads} thread(s)")
    print(f"{'step':14s} {'median ms':>10s} {'p99 ms':>10s} {'mean ms':>10s}")
    for name, r in results["backends"].items():
        print(f"{name:14s} {r['median_ms']:10.4f} {r['p99_ms']:10.4f} {r['mean_ms']:10.4f}")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
