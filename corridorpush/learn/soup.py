"""Weight averaging of policies from one lineage (a "model soup"): ``corridorpush soup``.

Checkpoints of the same training lineage (snapshots of one run, or runs warm-started from the
same policy) sit in one basin of the loss, and the uniform average of their actors acts better
than the typical member: checkpoint-to-checkpoint variance on the Table XI protocol is larger
than the evaluation's own noise (docs/results.md, session 32), and averaging removes part of it.

    corridorpush soup --out soup.pt runs/base/model_4350.pt runs/base/model_4850.pt ...
    corridorpush soup --out full.pt --critics-from runs/base/model_latest.pt a.pt b.pt c.pt

What the result holds:

* the actor's weights: the mean of the members' ``actor.*`` tensors;
* the actor normaliser: the moments of the equal-weight mixture of the members' statistics,
  ``mean = (1/M) sum_m mean_m`` and ``var = (1/M) sum_m (var_m + mean_m^2) - mean^2`` (each
  member's normaliser describes the observations its actor was trained on; the mixture is their
  union), ``count`` the members' mean count;
* without ``critics_from``: an actor-only snapshot (:func:`checkpoint.actor_snapshot`'s form)
  that ``evaluate``, ``play``, ``export`` and ``bench/snapshot_curve.py`` read;
* with ``critics_from`` (a learner or policy checkpoint with critics): that file's critic, cost
  critic, critic normaliser and action noise (``log_std``), so that the soup ships in the form
  of ``corridorpush/policies/full.pt`` (:func:`checkpoint.policy_checkpoint`) and warm-starts
  training;
* configs and dims of ``critics_from`` (else of the first member), the iteration and counters of
  the latest member, and ``soup``: one row per member (file name, iteration).

Members must agree on dims and actor shapes; anything else is refused with the file named.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from .checkpoint import FORMAT, VERSION, atomic_save, read_checkpoint

MAX_MEMBERS = 256


def _actor(ckpt: dict) -> dict[str, torch.Tensor]:
    return {k: v for k, v in ckpt["policy"].items() if k.startswith("actor.")}


def _check_members(ckpts: list[dict], names: list[str]) -> None:
    if not 1 <= len(ckpts) <= MAX_MEMBERS:
        raise ValueError(f"checkpoints: {len(ckpts)} given; allowed range [1, {MAX_MEMBERS}]")
    ref_dims = ckpts[0]["dims"]
    ref_shapes = {k: tuple(v.shape) for k, v in _actor(ckpts[0]).items()}
    if not ref_shapes:
        raise ValueError(f"checkpoints: {names[0]} holds no actor weights (actor.*)")
    for ck, name in zip(ckpts, names):
        if ck["dims"] != ref_dims:
            raise ValueError(f"checkpoints: {name} has dims {ck['dims']}; {names[0]} has "
                             f"{ref_dims} (members must come from one lineage)")
        shapes = {k: tuple(v.shape) for k, v in _actor(ck).items()}
        if shapes != ref_shapes:
            raise ValueError(f"checkpoints: the actor of {name} has other layers or shapes than "
                             f"that of {names[0]} ({shapes} vs {ref_shapes})")
        if (ck["actor_normalizer"] is None) != (ckpts[0]["actor_normalizer"] is None):
            raise ValueError(f"checkpoints: {name} and {names[0]} differ in having an actor "
                             "normaliser (train.empirical_normalization)")
        for k, v in _actor(ck).items():
            if not torch.isfinite(v).all():
                raise ValueError(f"checkpoints: {name} has non-finite weights in {k}")


def mixture_normalizer(norms: list[dict]) -> dict[str, torch.Tensor]:
    """Mean, variance and count of the equal-weight mixture of normaliser statistics."""
    mean = torch.stack([n["mean"].double() for n in norms]).mean(0)
    second = torch.stack([n["var"].double() + n["mean"].double() ** 2 for n in norms]).mean(0)
    var = (second - mean ** 2).clamp_min(0.0)
    count = torch.stack([torch.as_tensor(n["count"], dtype=torch.float64) for n in norms]).mean()
    dtype = norms[0]["mean"].dtype
    return {"mean": mean.to(dtype), "var": var.to(norms[0]["var"].dtype), "count": count}


def average_checkpoints(ckpts: list[dict], names: list[str] | None = None,
                        critics_from: dict | None = None) -> dict:
    """The soup of ``ckpts`` (learner checkpoints, policy files or actor-only snapshots, as
    :func:`checkpoint.read_checkpoint` returns them); see the module docstring."""
    names = list(names) if names is not None else [f"member {i}" for i in range(len(ckpts))]
    if len(names) != len(ckpts):
        raise ValueError(f"names: {len(names)} for {len(ckpts)} checkpoints")
    _check_members(ckpts, names)
    if critics_from is not None:
        if critics_from["dims"] != ckpts[0]["dims"]:
            raise ValueError(f"critics_from: dims {critics_from['dims']} differ from the "
                             f"members' {ckpts[0]['dims']}")
        if critics_from.get("actor_only") or not critics_from.get("cost_critic"):
            raise ValueError("critics_from: the checkpoint holds no critics (an actor-only "
                             "snapshot); give a learner checkpoint or a policy file")
    actor = {k: torch.stack([_actor(c)[k].double() for c in ckpts]).mean(0).to(v.dtype)
             for k, v in _actor(ckpts[0]).items()}
    norm = (mixture_normalizer([c["actor_normalizer"] for c in ckpts])
            if ckpts[0]["actor_normalizer"] is not None else None)
    latest = max(ckpts, key=lambda c: int(c["iteration"]))
    src = critics_from if critics_from is not None else ckpts[0]
    counters = {k: v for k, v in dict(latest.get("counters") or {}).items() if k != "stats"}
    soup = {"format": FORMAT, "version": VERSION, "iteration": int(latest["iteration"]),
            "configs": src["configs"], "dims": src["dims"], "actor_normalizer": norm,
            "algorithm": {}, "env": {}, "rng": {}, "obs": None, "counters": counters,
            "policy_only": True,
            "soup": [{"file": n, "iteration": int(c["iteration"])} for c, n in zip(ckpts, names)]}
    if critics_from is None:
        return dict(soup, policy=actor, cost_critic={}, critic_normalizer=None, actor_only=True)
    rest = {k: v for k, v in critics_from["policy"].items() if not k.startswith("actor.")}
    return dict(soup, policy={**rest, **actor}, cost_critic=critics_from["cost_critic"],
                critic_normalizer=critics_from["critic_normalizer"],
                critics_iteration=int(critics_from["iteration"]))


def add_soup_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("soup", allow_abbrev=False,
                              help="average the actors of checkpoints of one lineage (weight "
                                   "averaging) into one policy file")
    p.add_argument("checkpoints", nargs="+", help="learner checkpoints, policy files or "
                                                  "actor-only snapshots (model_*.pt)")
    p.add_argument("--out", required=True, help="the policy file to write")
    p.add_argument("--critics-from", default=None,
                   help="a checkpoint with critics whose critics, critic normaliser and action "
                        "noise the result takes (it then warm-starts training, like "
                        "corridorpush/policies/full.pt); default: an actor-only file")
    return p


def _read(path, param: str) -> dict:
    try:
        return read_checkpoint(path)
    except FileNotFoundError as e:
        raise ValueError(f"{param} = {str(path)!r}: {e}") from e


def run_soup(args: argparse.Namespace) -> int:
    paths = [Path(p) for p in args.checkpoints]
    ckpts = [_read(p, "checkpoints") for p in paths]
    critics = _read(args.critics_from, "--critics-from") if args.critics_from else None
    out = atomic_save(average_checkpoints(ckpts, [p.name for p in paths], critics), args.out)
    its = ", ".join(str(int(c["iteration"])) for c in ckpts)
    print(f"soup of {len(ckpts)} checkpoints (iterations {its}) -> {out}"
          + (f" (critics of {args.critics_from})" if critics is not None else " (actor only)"))
    return 0
