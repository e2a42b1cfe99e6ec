"""Training over several processes / GPUs with ``torch.distributed``, launched by ``torchrun``.

One process ("rank") per GPU, each with its own env (``seed + rank``, device ``cuda:LOCAL_RANK``;
gloo on CPU) and a full copy of the networks. What is combined across the ``W`` ranks, so that
every rank holds the same learner state and one update equals the single-process update on the
union of the ranks' batches (each rank: ``N`` envs, minibatches of ``M = T N / num_mini_batches``
samples, so every rank's minibatch has the same size)::

    initial parameters      broadcast from rank 0
    gradients g             g <- (1/W) sum_r g_r   (one flattened buffer, after backward, before
                                                    clipping: the clip sees the averaged gradient)
    minibatch KL, losses    (1/W) sum_r            (every rank picks the same learning rate)
    advantage statistics    mean = sum_r S1_r / n,  var = sum_r S2_r / (n - 1)   (global, per k)
    NP3O ReLU gate          1[(1/W) sum_r (L^C_k,r + mean v_k,r) > 0]   (from the global mean)
    CaT batch maximum       max_r max_n v_k
    observation normaliser  count-weighted merge of (n, sum(x - mu), sum((x - mu)^2)) per step
    logged statistics       sums over ranks (means re-weighted by sample counts)
    rollout finite / stop   all ranks skip or stop together (min / max of a flag)
    curriculum r_1 share    (sum of shares, episode count) summed before ``Curriculum.update``

Mean of equal-size per-rank means = mean over the union, so the averaged gradient is the gradient
of the combined minibatch's loss; the only nonlinearity over samples, NP3O's per-constraint ReLU,
is applied to the global mean (its gradient ``1[g > 0] grad g`` is linear in ``grad g``).

Checkpoints are written by rank 0 only; every rank reads the same file. Rank 0 restores its env
state, current observation and RNG exactly; the other ranks keep only the rank-independent env
state (:func:`shared_env_state`: curriculum and step counter), start their envs from reset and
reseed with :func:`rank_seed`. So a resume with any rank count keeps the learner state (networks,
normalisers, optimiser, learning rate, NP3O/CaT state, iteration, counters, curriculum) exactly.
"""

from __future__ import annotations

import datetime
import os
import warnings

import torch
import torch.distributed as dist

NVLS_ENV = "NCCL_NVLS_ENABLE"
"""Set to "0" unless the user set it: NVLink multicast (NVLS) stays off by default."""
SEED_STRIDE = 1_000_003
"""rank_seed: seed + rank + SEED_STRIDE * iteration (a prime, so resumed streams do not repeat)."""


class Distributed:
    """This process's place in a ``torch.distributed`` job and the collectives the learner uses.

    All reductions work in place on tensors of this rank's device and return the tensor."""

    def __init__(self, rank: int, world_size: int, local_rank: int, backend: str,
                 device: torch.device):
        self.rank, self.world_size, self.local_rank = int(rank), int(world_size), int(local_rank)
        self.backend, self.device = backend, torch.device(device)

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that writes checkpoints, logs and TensorBoard."""
        return self.rank == 0

    def __repr__(self) -> str:
        return (f"Distributed(rank={self.rank}, world_size={self.world_size}, "
                f"local_rank={self.local_rank}, backend={self.backend!r}, device={self.device})")

    # ------------------------------------------------------------------ reductions
    def all_reduce_sum(self, t: torch.Tensor) -> torch.Tensor:
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        return t

    def all_reduce_mean(self, t: torch.Tensor) -> torch.Tensor:
        """(1/W) sum_r t_r (gloo has no AVG: sum, then divide)."""
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        return t.div_(self.world_size)

    def all_reduce_max(self, t: torch.Tensor) -> torch.Tensor:
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return t

    def all_reduce_min(self, t: torch.Tensor) -> torch.Tensor:
        dist.all_reduce(t, op=dist.ReduceOp.MIN)
        return t

    def all_reduce_gradients(self, params, extra: torch.Tensor | None = None
                             ) -> torch.Tensor | None:
        """Average the ``.grad`` of ``params`` over ranks in one flattened buffer, plus
        ``extra`` (any 1-D float tensor, e.g. the minibatch's loss and KL) in the same message.
        Parameters without a gradient are left out (the same ones on every rank). Returns the
        averaged ``extra`` (a new tensor) or None."""
        grads = [p.grad for p in params if p.grad is not None]
        parts = [g.reshape(-1) for g in grads]
        if extra is not None:
            parts.append(extra.detach().reshape(-1).to(grads[0].dtype if grads else extra.dtype))
        if not parts:
            return None
        flat = self.all_reduce_mean(torch.cat(parts))
        offset = 0
        for g in grads:                       # copy the averaged gradient back, in order
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()
        return flat[offset:] if extra is not None else None

    # ------------------------------------------------------------------ state
    def broadcast_modules(self, *modules: torch.nn.Module, src: int = 0) -> None:
        """Copy every parameter and buffer of ``modules`` from rank ``src`` to all ranks."""
        for m in modules:
            for t in m.state_dict().values():
                if isinstance(t, torch.Tensor):
                    dist.broadcast(t, src=src)

    def broadcast_object(self, obj, src: int = 0):
        """A picklable object from rank ``src`` (e.g. the run folder name)."""
        box = [obj if self.rank == src else None]
        dist.broadcast_object_list(box, src=src, device=self._object_device())
        return box[0]

    def check_equal(self, name: str, value: int) -> None:
        """ValueError on every rank if ``value`` (an int) differs between ranks."""
        mine = torch.tensor([int(value), -int(value)], dtype=torch.float64, device=self.device)
        self.all_reduce_max(mine)                      # [max v, -min v]
        hi, lo = int(mine[0].item()), -int(mine[1].item())
        if hi != lo:
            raise ValueError(f"{name} differs between ranks (from {lo} to {hi}; this rank "
                             f"{self.rank} has {value}): every rank needs the same {name}")

    def barrier(self) -> None:
        dist.barrier()

    def _object_device(self) -> torch.device | None:
        return self.device if self.backend == "nccl" else None


def world_size_from_env() -> int:
    """``WORLD_SIZE`` set by torchrun (1 when unset). ValueError if it is not an integer >= 1."""
    return _env_int("WORLD_SIZE", 1, 1, None)


def _env_int(name: str, default: int, lo: int, hi: int | None) -> int:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        v = int(raw)
    except ValueError:
        v = None
    if v is None or v < lo or (hi is not None and v > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f"[{lo}, inf)"
        raise ValueError(f"environment variable {name}={raw!r}; allowed: an integer in {rng}")
    return v


def init_from_env(device: str | None = None, timeout_s: float = 1800.0) -> Distributed | None:
    """Join the job that torchrun (or a test) describes in ``RANK``, ``WORLD_SIZE``,
    ``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``; returns None for a single process
    (``WORLD_SIZE`` unset or 1).

    ``device``: ``"cpu"`` (gloo), ``"cuda"`` / ``"cuda:K"`` / None with CUDA present (NCCL on
    ``cuda:LOCAL_RANK``: one GPU per rank, whatever index was given), None without CUDA (cpu).
    ``NCCL_NVLS_ENABLE`` is set to ``0`` unless already set. Raises ValueError for bad variables.
    """
    world = world_size_from_env()
    if world == 1:
        return None
    rank = _env_int("RANK", -1, 0, world - 1)
    if rank < 0:
        raise ValueError(f"WORLD_SIZE={world} but RANK is unset; launch with torchrun "
                         "(it sets RANK, LOCAL_RANK, MASTER_ADDR, MASTER_PORT)")
    local_rank = _env_int("LOCAL_RANK", rank, 0, world - 1)
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        kind = torch.device(device).type
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"device {device!r}; allowed for distributed training: cpu, cuda") from e
    if kind == "cuda":
        n_gpu = torch.cuda.device_count()
        if local_rank >= n_gpu:
            raise ValueError(f"LOCAL_RANK={local_rank} but this host has {n_gpu} CUDA "
                             f"device(s); allowed: --nproc-per-node <= {n_gpu}")
        dev, backend = torch.device("cuda", local_rank), "nccl"
        torch.cuda.set_device(dev)
        os.environ.setdefault(NVLS_ENV, "0")
    elif kind == "cpu":
        dev, backend = torch.device("cpu"), "gloo"
    else:
        raise ValueError(f"device {device!r}; allowed for distributed training: cpu, cuda")
    if not dist.is_initialized():
        missing = [v for v in ("MASTER_ADDR", "MASTER_PORT") if not os.environ.get(v)]
        if missing:
            raise ValueError(f"{', '.join(missing)} unset; launch with torchrun or set them")
        dist.init_process_group(backend, rank=rank, world_size=world,
                                timeout=datetime.timedelta(seconds=timeout_s))
    elif dist.get_rank() != rank or dist.get_world_size() != world:
        raise ValueError(f"a process group (rank {dist.get_rank()} of "
                         f"{dist.get_world_size()}) exists that does not match RANK={rank}, "
                         f"WORLD_SIZE={world}")
    return Distributed(rank, world, local_rank, backend, dev)


def shutdown(ctx: Distributed | None) -> None:
    """Leave the process group (no-op for a single process). All ranks meet at a barrier first:
    a rank that tears its gloo connections down while a peer is still in its last collective
    makes that peer abort (SIGABRT), seen on a loaded 2-core machine."""
    if ctx is not None and dist.is_initialized():
        try:
            dist.barrier()
        finally:
            dist.destroy_process_group()


def is_main(ctx: Distributed | None) -> bool:
    """True for a single process and for rank 0."""
    return ctx is None or ctx.is_main


def graph_wanted(option: str, value: bool | None, device: torch.device,
                 ctx: Distributed | None) -> bool:
    """Whether a CUDA-graph option of ``train`` (``graph_update``, ``graph_collect``) is on:
    ``None`` turns it on where it captures (a CUDA device, one rank); ``True`` with several
    ranks stays off, with a warning naming ``train.<option>`` (their collectives run eagerly)."""
    if value is None:
        return device.type == "cuda" and ctx is None
    if value and ctx is not None:
        warnings.warn(f"train.{option} is not supported with several ranks: it runs eagerly")
        return False
    return bool(value)


def rank_seed(seed: int, rank: int, iteration: int = 0) -> int:
    """Seed of rank ``rank``'s torch/numpy/python RNGs: ``seed + rank`` at the start and
    ``seed + rank + SEED_STRIDE * iteration`` for ranks > 0 resumed at ``iteration``."""
    return int(seed) + int(rank) + SEED_STRIDE * int(iteration)


def shared_env_state(state):
    """The rank-independent part of an env's ``state_dict()``, for ranks other than 0 on resume.

    ``corridorpush.sim.Sim``: the curriculum (``"task"``) and the step counter (``"steps"``,
    which times the curriculum updates, so all ranks meet at the same collective); loading a
    state without ``"arrays"`` restores just those. Envs without such a part (the toy task:
    per-env state only): None, nothing is loaded."""
    if isinstance(state, dict) and "task" in state:
        return {"task": state["task"], "steps": state.get("steps", 0)}
    return None


def sync_curriculum_share(env, ctx: Distributed) -> bool:
    """Make ``env``'s curriculum see the r_1 share of all ranks' episodes.

    ``Sim.step`` reads ``env.stats.pop_r1_share()`` every 24 steps (the same steps on every
    rank); its ``share_reducer`` hook first sums the device accumulator (sum of episode shares,
    episode count) over the ranks, so every rank feeds the same share to ``Curriculum.update``
    and holds the same level. Returns False (and changes nothing) for an env without that hook
    (the toy task)."""
    stats = getattr(env, "stats", None)
    if stats is None or not hasattr(stats, "share_reducer"):
        return False

    def reduce(view: torch.Tensor) -> None:
        ctx.all_reduce_sum(view)
        if view.is_cuda:
            torch.cuda.current_stream(view.device).synchronize()

    stats.share_reducer = reduce
    return True

