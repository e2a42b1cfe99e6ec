"""Checkpoint files: atomic writes, checked reads, RNG state, and ``load_policy``.

A checkpoint is one ``torch.save`` dict (``FORMAT``/``VERSION`` tagged) holding the actor-critic,
the cost critic, both normalisers, the optimiser, learning rate, NP3O penalty and CaT state,
``env.state_dict()``, the configs, the torch/numpy/python RNG states, the runner's current
(normalised) observation and its counters. Files are written to a temporary name in the same
folder, flushed to disk and moved into place with ``os.replace``, so a killed run leaves either
the previous file or the new one, never a partial one.
"""

from __future__ import annotations

import os
import random
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .modules import MLP, EmpiricalNormalization, InferencePolicy

FORMAT = "corridorpush-ppo"
VERSION = 1
LATEST = "model_latest.pt"
REQUIRED_KEYS = ("format", "version", "iteration", "policy", "cost_critic", "actor_normalizer",
                 "critic_normalizer", "algorithm", "env", "configs", "dims", "rng", "obs",
                 "counters")


def _fsync_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically (tmp file + fsync + ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _fsync_write(path, lambda f: torch.save(obj, f))
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _fsync_write(path, lambda f: f.write(text.encode()))
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run folder (its ``model_latest.pt``). FileNotFoundError if absent."""
    p = Path(path)
    if p.is_dir():
        p = p / LATEST
    if not p.is_file():
        raise FileNotFoundError(f"checkpoint not found: {p} (give a model_*.pt file or a run "
                                f"folder holding {LATEST})")
    return p


def _is_torchscript(p: Path) -> bool:
    """A TorchScript archive (a zip with a ``code/`` folder), not a ``torch.save`` checkpoint."""
    if not zipfile.is_zipfile(p):
        return False
    with zipfile.ZipFile(p) as z:
        return any("/code/" in n for n in z.namelist())


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Load and check a checkpoint. FileNotFoundError if missing; ValueError if it is corrupt,
    truncated, or not a corridorpush learner checkpoint."""
    p = resolve_checkpoint(path)
    if _is_torchscript(p):
        raise ValueError(f"checkpoint {p} is a TorchScript file, not a learner checkpoint; an "
                         "export (its folder, or a policy.pt with its policy.json beside it) is "
                         "evaluated and played as deployed")
    try:
        # weights_only=False: env.state_dict() may hold arbitrary picklable objects; only load
        # checkpoints from run folders you trust.
        ckpt = torch.load(p, map_location=map_location, weights_only=False)
    except Exception as e:  # torch raises several types for damaged files
        raise ValueError(f"checkpoint {p} is corrupt or unreadable "
                         f"({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"checkpoint {p} is not a corridorpush learner checkpoint "
                         f"(format tag {FORMAT!r} missing)")
    if ckpt.get("version") != VERSION:
        raise ValueError(f"checkpoint {p} has version {ckpt.get('version')}; this learner "
                         f"reads version {VERSION}")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise ValueError(f"checkpoint {p} lacks {', '.join(missing)}")
    return ckpt


def rng_state() -> dict:
    """torch (CPU and every CUDA device), numpy and python RNG states."""
    np_state = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            "numpy": (np_state[0], torch.from_numpy(np_state[1].copy()), *np_state[2:]),
            "python": random.getstate()}


def set_rng_state(state: dict) -> None:
    # RNG states are CPU byte tensors, whatever map_location moved them to
    torch.set_rng_state(state["torch"].cpu())
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])
    name, keys, *rest = state["numpy"]
    np.random.set_state((name, keys.cpu().numpy(), *rest))
    random.setstate(state["python"])


def load_policy(checkpoint_path: str | Path, device: str | torch.device = "cpu"
                ) -> InferencePolicy:
    """Rebuild the deployable policy (normaliser + actor mean) from a checkpoint alone.

    Returns an :class:`InferencePolicy` in eval mode: raw actor observation (B, A) -> mean
    action (B, U). Its ``.dims`` attribute gives ``num_actor_obs``, ``num_actions``, ...
    """
    return _policy_from(read_checkpoint(checkpoint_path, map_location=device), device)


def _policy_from(ckpt: dict, device) -> InferencePolicy:
    dims, train = ckpt["dims"], ckpt["configs"]["train"]
    actor = MLP(dims["num_actor_obs"], train["actor_hidden_dims"], dims["num_actions"])
    actor_sd = {k[len("actor."):]: v for k, v in ckpt["policy"].items()
                if k.startswith("actor.")}
    actor.load_state_dict(actor_sd)
    if ckpt["actor_normalizer"] is not None:
        norm: nn.Module = EmpiricalNormalization(dims["num_actor_obs"])
        norm.load_state_dict(ckpt["actor_normalizer"])
    else:
        norm = nn.Identity()
    policy = InferencePolicy(actor, norm).to(device).eval()
    policy.dims = dict(dims)
    return policy


def _require_keys(ckpt: dict, who: str) -> None:
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise ValueError(f"{who}: the checkpoint lacks {', '.join(missing)}")


def actor_snapshot(ckpt: dict) -> dict:
    """A small copy of a learner checkpoint that :func:`load_policy` and the evaluation read:
    the actor's weights, the actor normaliser, configs, dims, iteration and counters (env steps,
    wall time); critics, optimiser, env state, RNGs and observation are left out (about 2 MB
    instead of 12 at Table I's sizes). ``policy_only`` and ``actor_only`` are set."""
    _require_keys(ckpt, "actor_snapshot")
    counters = {k: v for k, v in dict(ckpt["counters"] or {}).items() if k != "stats"}
    return dict(ckpt, policy={k: v for k, v in ckpt["policy"].items() if k.startswith("actor.")},
                cost_critic={}, critic_normalizer=None, algorithm={}, env={}, rng={}, obs=None,
                counters=counters, policy_only=True, actor_only=True)


def policy_checkpoint(ckpt: dict) -> dict:
    """The form a policy ships in (``corridorpush/policies/full.pt``): a learner checkpoint
    without optimiser, env state, RNGs and observation, but with both critics and the
    normalisers, so that :meth:`OnPolicyRunner.load` can warm-start training from it.
    ``policy_only`` is set."""
    _require_keys(ckpt, "policy_checkpoint")
    if ckpt.get("actor_only"):
        raise ValueError("policy_checkpoint: the checkpoint is an actor-only snapshot")
    return dict(ckpt, algorithm={}, env={}, rng={}, obs=None, policy_only=True)


def portable_learner(ckpt: dict) -> dict:
    """A learner checkpoint that resumes on another machine at any env count: optimiser, both
    critics, normalisers, counters and the env's rank-independent part (the Sim's curriculum and
    step counter) are kept; the per-env Sim state, the observation and the RNGs are dropped, and
    ``counters["num_envs"]`` is 0, which :meth:`OnPolicyRunner.load` reads as "the envs restart
    from reset". ``bench/gpu_train_eval.sh`` brings learners back in this form (about 12 MB for
    Full, whatever the env count)."""
    _require_keys(ckpt, "portable_learner")
    if ckpt.get("actor_only") or ckpt.get("policy_only"):
        raise ValueError("portable_learner: the checkpoint has no optimiser state (a policy or "
                         "actor-only file); pass a learner checkpoint (model_*.pt of a run)")
    from .distributed import shared_env_state
    return dict(ckpt, env=shared_env_state(ckpt["env"]), obs=None, rng={},
                counters=dict(ckpt["counters"], num_envs=0))


PRETRAINED = ("full", "noc", "noa")
"""Policies shipped in the package (corridorpush/policies/<name>.pt, described in <name>.json):
the Full model the README's main job runs (with its critics, so that training can warm-start from
it) and the paper's two ablations as actor-only files (:func:`actor_snapshot`), for Table XI."""


def pretrained_path(name: str = "full") -> Path:
    """The file of a shipped policy (corridorpush/policies/<name>.pt); raises if it is unknown or
    not installed."""
    if name not in PRETRAINED:
        raise ValueError(f"name = {name!r}; allowed: {', '.join(PRETRAINED)}")
    path = Path(__file__).resolve().parents[1] / "policies" / f"{name}.pt"
    if not path.is_file():
        raise FileNotFoundError(f"the pretrained policy {path} is not installed")
    return path


def pretrained(name: str = "full", device: str | torch.device = "cpu"):
    """A shipped policy and the SimConfig it was trained with: ``(InferencePolicy, SimConfig)``.

        policy, cfg = cp.pretrained()
        sim = cp.Sim(cfg, num_envs=16, device="cpu")
        obs = sim.reset()
        with torch.no_grad():
            out = sim.step(policy(obs.actor))
    """
    from ..config import SimConfig

    ckpt = read_checkpoint(pretrained_path(name), map_location=device)
    sim = ckpt["configs"].get("sim")
    return _policy_from(ckpt, device), (SimConfig.from_dict(sim) if sim else SimConfig())
