"""Build Warp's CUDA kernel cache on a machine without a GPU, for the GPU machine to start warm.

    WARP_CACHE_PATH=/tmp/aot python bench/aot_cache.py --arch 90 --pack .warpcache_a

A fresh GPU machine compiles every kernel of the simulation again (three minutes and more of
device time with Newton's collision on heightfield terrain). Warp compiles CUDA code with NVRTC,
which needs no driver, and names each compiled module by a hash of its code and options, not of
the device. So this script

1. runs, on the CPU and at a few envs, the code paths a GPU command takes (``bench/env_steps.py``
   with its ``--split`` stages and the given variants, one PPO iteration of ``corridorpush
   train``), which creates every Warp module those paths launch;
2. compiles each of those modules ahead of time for ``--arch`` (``wp.compile_aot_module``) into
   the cache at ``WARP_CACHE_PATH``, as the GPU machine would name it;
3. with ``--pack DIR``, writes the CUDA half of the cache (binaries and their metadata, no
   sources, no CPU objects) as ``DIR/warpcache.tar.xz.partNN`` (15 MiB parts), the form
   ``bench/gpu_train_eval.sh`` unpacks into ``WARP_CACHE_PATH``.

A launch with its own ``block_dim`` (MuJoCo Warp's tiled Cholesky, line search and gradient
kernels, Newton's narrow phase) makes a module variant per block size, named by it. The CPU
runs them at block size 1, so the script records the block size each launch asks for and
compiles those variants too; where the CPU asks for 1 because it is a CPU (Newton's narrow
phase, MuJoCo Warp's sparse LD solve), it also compiles 128, their GPU size. A kernel chosen by
device type is not covered and is compiled on the GPU as before; the script reports how many
modules and variants it built (in session 18 the H200 still compiled 19 modules that the
cache of default block sizes lacked, 88 s; in session 51 it compiled 6, Newton's tiled forward
kinematics and narrow-phase variants, 54 s). ``PACK_CACHE=1 bash bench/gpu_train_eval.sh``
brings a GPU's whole cache back, a superset of this one and the better one to carry.
``--format`` must match what the GPU machine's Warp picks: ``cubin`` where the driver is older
than Warp's CUDA toolkit (driver 580 = CUDA 13.0 against Warp 1.19's 13.4 here), else ``ptx``
(at ``--arch`` or lower).
"""
from __future__ import annotations

import argparse
import io
import os
import sys
import tarfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


CPU_ONLY_BLOCK = {1: (128,)}   # a block size the CPU is handed -> the GPU's size for those launches


class BlockDimRecorder:
    """Records, per Warp module name, the ``block_dim`` its kernels were launched with (through
    ``wp.launch`` and ``wp.launch_tiled``, as MuJoCo Warp and Newton call them) while active."""

    def __init__(self):
        self.block_dims: dict[str, set[int]] = {}

    def __enter__(self):
        import warp as wp
        self._orig = wp.launch, wp.launch_tiled

        def wrap(fn):
            def launch(kernel, *args, **kwargs):
                bd = kwargs.get("block_dim")
                if bd is not None and int(bd) > 0:
                    self.block_dims.setdefault(kernel.module.name, set()).add(int(bd))
                return fn(kernel, *args, **kwargs)
            return launch

        wp.launch, wp.launch_tiled = wrap(self._orig[0]), wrap(self._orig[1])
        return self

    def __exit__(self, *exc):
        import warp as wp
        wp.launch, wp.launch_tiled = self._orig
        return False

    def gpu_variants(self, module) -> list[int]:
        """The block sizes (other than the module's default) a GPU run launches this module with."""
        out = set()
        for bd in self.block_dims.get(module.name, ()):
            out.update(CPU_ONLY_BLOCK.get(bd, (bd,)))
        out.discard(module.options["block_dim"])
        return sorted(out)


def exercise(variants: list[str], envs: int) -> None:
    """Run the GPU command's code paths on the CPU, small, so that their modules exist."""
    sys.path.insert(0, str(ROOT / "bench"))
    import env_steps
    vargs = [a for v in variants for a in ("--variant", v)]
    env_steps.main(["--device", "cpu", "--envs", str(envs), "--steps", "2", "--repeats", "1",
                    "--split", "--terrain", "mixed", "--out", "/tmp/aot_bench", *vargs])
    from corridorpush.cli import main as cli
    rc = cli(["train", "--preset", "full", "--num-envs", str(envs), "--device", "cpu",
              "--max-iterations", "1", "--run-dir", f"/tmp/aot_train_{os.getpid()}"])
    if rc:
        raise RuntimeError(f"the training exercise failed with exit status {rc}")


def compile_loaded(arch: int, use_ptx: bool, names=None,
                   recorder: BlockDimRecorder | None = None) -> tuple[int, list[str]]:
    """AOT-compile every module that was loaded in this process (or those of ``names`` among
    them), at its default block size and at each one ``recorder`` saw its launches ask for.
    Returns (binaries built, failures)."""
    import warp as wp
    from warp._src.context import user_modules
    built, failed = 0, []
    for name, module in list(user_modules.items()):
        if not module.execs:          # defined but never launched: the GPU run will not need it
            continue
        if names is not None and name not in names:
            continue
        try:
            wp.compile_aot_module(module, arch=arch, use_ptx=use_ptx)
            built += 1
            for bd in (recorder.gpu_variants(module) if recorder is not None else ()):
                # Warp's own per-variant compile (Module.load does the same on the GPU): the
                # binary lands under get_module_identifier(block_dim=bd), the name looked up there
                module._compile(None, output_arch=arch, use_ptx=use_ptx,
                                options=module.resolve_options(wp.config, block_dim=bd))
                built += 1
        except Exception as exc:      # noqa: BLE001 - report and go on: the GPU compiles it
            failed.append(f"{name}: {type(exc).__name__}: {exc}"[:300])
    return built, failed


def pack(cache: Path, dest: Path, part_bytes: int = 15 * 2**20) -> list[Path]:
    """The CUDA binaries and metadata of the cache as parts of one tar.xz under dest (Python's
    tarfile and lzma: no external tools)."""
    files = sorted(p for p in cache.rglob("*")
                   if p.is_file() and p.suffix in (".cubin", ".ptx", ".meta")
                   and any(q.suffix in (".cubin", ".ptx") for q in p.parent.iterdir()))
    if not files:
        raise RuntimeError(f"no CUDA binaries under {cache}: nothing to pack")
    dest.mkdir(parents=True, exist_ok=True)
    for old in dest.glob("warpcache.tar.xz.part*"):
        old.unlink()
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz", preset=6) as tar:
        for f in files:
            tar.add(f, arcname=str(f.relative_to(cache)))
    blob = buf.getvalue()
    parts = []
    for k in range(0, len(blob), part_bytes):
        parts.append(dest / f"warpcache.tar.xz.part{k // part_bytes:02d}")
        parts[-1].write_bytes(blob[k:k + part_bytes])
    return parts


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--arch", type=int, default=90, help="CUDA compute capability (H100/H200: 90)")
    p.add_argument("--format", choices=("cubin", "ptx"), default="cubin")
    p.add_argument("--envs", type=int, default=2, help="envs of the CPU exercise")
    p.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE[,KEY=VALUE]",
                   help="bench/env_steps.py variants the GPU command will time (repeatable)")
    p.add_argument("--pack", type=Path, help="write the CUDA cache as parts into this folder")
    args = p.parse_args(argv)
    if not 30 <= args.arch <= 200:
        p.error(f"--arch = {args.arch}: a CUDA compute capability as an integer, 30-200 (90 = sm_90)")
    if args.envs < 1:
        p.error(f"--envs = {args.envs}: at least 1")
    if not os.environ.get("WARP_CACHE_PATH"):
        p.error("set WARP_CACHE_PATH to the cache folder to fill (the GPU machine's layout)")
    import warp as wp
    wp.init()
    t0 = time.perf_counter()
    with BlockDimRecorder() as rec:
        exercise(args.variant, args.envs)
    t1 = time.perf_counter()
    built, failed = compile_loaded(args.arch, args.format == "ptx", recorder=rec)
    t2 = time.perf_counter()
    print(f"exercise {t1 - t0:.0f} s; compiled {built} module variants for sm_{args.arch} "
          f"({args.format}) in {t2 - t1:.0f} s; {len(failed)} failed")
    for line in failed:
        print("  failed:", line)
    if args.pack:
        parts = pack(Path(os.environ["WARP_CACHE_PATH"]), args.pack)
        print("packed:", ", ".join(f"{q} ({q.stat().st_size / 1e6:.1f} MB)" for q in parts))
    return 1 if failed and not built else 0


if __name__ == "__main__":
    sys.exit(main())
