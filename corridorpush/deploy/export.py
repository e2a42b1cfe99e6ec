"""Export the actor (observation normaliser folded in) as torch.export, TorchScript and ONNX
programs, with a JSON contract.

An export folder holds up to four files::

    policy.json   the contract (PolicyContract): observation layout, action scaling, joint order,
                  control rate, PD gains, leg kinematics for the observation builder
    policy.pt2    torch.export ExportedProgram: raw (B, 690) actor history -> (B, 12) mean action,
                  model joint order, dynamic batch (torch.export.load(...).module())
    policy.pt     the same as TorchScript (torch.jit.load; deprecated by torch, still read)
    policy.onnx   the same graph for ONNX Runtime (input "obs", output "actions", dynamic batch)

The exported graph is ``actor(normaliser(obs))``: ``(obs - mean) / (sqrt(var) + eps)`` then the
MLP, so the deployment side feeds the raw scaled observation of :class:`ObservationBuilder` and
never sees the normaliser's statistics. Every policy file also carries the contract
(torch.export and TorchScript extra file / ONNX metadata), and :func:`load_exported`
(:mod:`~corridorpush.deploy.loader`) refuses a policy whose contract, input or output size, or
joint order disagrees with the JSON beside it or with this library. The contract itself lives in
:mod:`~corridorpush.deploy.contract` (NumPy only, for the robot); its names are re-exported here.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path
from typing import Any

from ..config import SimConfig
from .contract import (BACKENDS, CONTRACT_FORMAT, CONTRACT_KEY,  # noqa: F401 (re-exported)
                       CONTRACT_VERSION, FILES, FORMATS, FRAMES, MAX_BATCH, ONNX_INPUT,
                       ONNX_OPSET, ONNX_OUTPUT, PolicyContract, contract_from_config,
                       export_config, is_export)
from .loader import ExportedPolicy, load_exported  # noqa: F401


def inference_module(actor, normalizer):
    """``actor(normalizer(obs))`` as one module (the learner's InferencePolicy), CPU, eval mode."""
    import copy

    from ..learn.modules import InferencePolicy
    pol = InferencePolicy(copy.deepcopy(actor).cpu(), copy.deepcopy(normalizer).cpu())
    return pol.eval()


def export_policy(policy, cfg: SimConfig | PolicyContract, out_dir: str | Path,
                  formats: tuple[str, ...] = FORMATS,
                  source: dict[str, Any] | None = None) -> dict[str, Path]:
    """Write ``policy.json`` and the policy files under ``out_dir``.

    ``policy`` maps the raw (B, obs_dim) actor history to (B, 12) actions (normaliser included,
    e.g. :func:`inference_module`). ``formats``: any of :data:`FORMATS`. Returns
    {"contract": ..., "pt2": ..., "torchscript": ..., "onnx": ...} (the formats written).
    """
    import torch
    bad = sorted(set(formats) - set(FORMATS))
    if bad or not formats:
        raise ValueError(f"formats = {formats!r}; allowed: one or more of "
                         f"{', '.join(map(repr, FORMATS))}")
    contract = cfg if isinstance(cfg, PolicyContract) else contract_from_config(cfg, source=source)
    contract = dataclasses.replace(contract, files={}, source=dict(source or contract.source))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    import copy
    policy = copy.deepcopy(policy).cpu().eval()   # the caller's module stays where it is
    example = torch.zeros(1, contract.obs_dim)
    try:
        with torch.no_grad():
            y = policy(example)
    except RuntimeError as e:
        raise ValueError(f"policy does not accept a (1, {contract.obs_dim}) observation (the "
                         f"contract's obs_dim): {e}") from None
    if tuple(y.shape) != (1, contract.action_dim):
        raise ValueError(f"policy maps (1, {contract.obs_dim}) to {tuple(y.shape)}; the contract "
                         f"needs (1, {contract.action_dim})")
    paths: dict[str, Path] = {}
    for fmt in FORMATS:
        if fmt in formats:
            contract.files[fmt] = FILES[fmt]
    text = json.dumps(contract.to_dict(), indent=2)
    if "pt2" in formats:
        paths["pt2"] = out / FILES["pt2"]
        batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
        with torch.no_grad():     # traced at batch 2: an example of 1 would fix the batch at 1
            program = torch.export.export(policy, (torch.zeros(2, contract.obs_dim),),
                                          dynamic_shapes=({0: batch},))
        torch.export.save(program, str(paths["pt2"]),
                          extra_files={f"{CONTRACT_KEY}.json": text})
    if "torchscript" in formats:
        paths["torchscript"] = out / FILES["torchscript"]
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript: deprecated, works
            traced = torch.jit.trace(policy, example, check_trace=True)
            torch.jit.save(traced, str(paths["torchscript"]),
                           _extra_files={f"{CONTRACT_KEY}.json": text})
    if "onnx" in formats:
        import onnx
        paths["onnx"] = out / FILES["onnx"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the legacy (TorchScript-based) exporter warns
            torch.onnx.export(policy, (example,), str(paths["onnx"]), input_names=[ONNX_INPUT],
                              output_names=[ONNX_OUTPUT], opset_version=ONNX_OPSET, dynamo=False,
                              dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}})
        model = onnx.load(str(paths["onnx"]))
        meta = model.metadata_props.add()
        meta.key, meta.value = CONTRACT_KEY, text
        onnx.checker.check_model(model)
        onnx.save(model, str(paths["onnx"]))
    paths["contract"] = out / "policy.json"
    paths["contract"].write_text(text)
    return paths


def _checkpoint_file(checkpoint: str | Path) -> Path:
    from ..learn.checkpoint import resolve_checkpoint
    try:
        return resolve_checkpoint(checkpoint)
    except FileNotFoundError as e:
        raise ValueError(f"checkpoint = {str(checkpoint)!r}: {e}") from None


def checkpoint_config(checkpoint: str | Path) -> SimConfig:
    """The SimConfig a checkpoint was trained with: its ``configs["sim"]`` entry, else the
    ``config.json`` of its run folder. ValueError if neither holds one."""
    from ..learn.checkpoint import read_checkpoint
    ckpt = _checkpoint_file(checkpoint)
    sim = read_checkpoint(ckpt)["configs"].get("sim")
    if sim is not None:
        return SimConfig.from_dict(sim)
    f = ckpt.parent / "config.json"
    if f.is_file() and json.loads(f.read_text()).get("sim"):
        return SimConfig.from_dict(json.loads(f.read_text())["sim"])
    raise ValueError(f"checkpoint {ckpt} holds no SimConfig and {f} has none: give the config "
                     "it was trained with (export --config)")


def export_checkpoint(checkpoint: str | Path, out_dir: str | Path, cfg: SimConfig | None = None,
                      formats: tuple[str, ...] = FORMATS) -> dict[str, Path]:
    """Export a runner checkpoint (``model_*.pt`` or its run folder): the learner's
    ``load_policy`` rebuilds normaliser + actor; the contract comes from ``cfg`` or the config
    saved with the checkpoint."""
    from ..learn.checkpoint import load_policy, read_checkpoint
    ckpt = _checkpoint_file(checkpoint)
    cfg = cfg if cfg is not None else checkpoint_config(ckpt)
    policy = load_policy(ckpt, "cpu")
    it = int(read_checkpoint(ckpt)["iteration"])
    return export_policy(policy, cfg, out_dir, formats,
                         source={"checkpoint": str(ckpt.resolve()), "iteration": it})
