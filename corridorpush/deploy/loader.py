"""Load an export and check it against its contract: torch.export (``policy.pt2``), TorchScript
(``policy.pt``) or ONNX Runtime (``policy.onnx``) behind one :class:`ExportedPolicy` call.

Torch and ONNX Runtime are imported only by the backend that is asked for.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from .contract import (BACKENDS, CONTRACT_KEY, ONNX_INPUT, ONNX_OUTPUT, PolicyContract,
                       _contract_path)


class ExportedPolicy:
    """A loaded, checked policy: ``policy(obs)`` maps (obs_dim,) or (B, obs_dim) float32 to (12,)
    or (B, 12) float32 actions (model joint order)."""

    def __init__(self, contract: PolicyContract, backend: str, run, path: Path):
        self.contract, self.backend, self._run, self.path = contract, backend, run, path

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if single:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.contract.obs_dim:
            raise ValueError(f"obs must have shape ({self.contract.obs_dim},) or "
                             f"(B, {self.contract.obs_dim}), got {np.shape(obs)}")
        y = self._run(np.ascontiguousarray(x))
        return y[0] if single else y


def load_exported(path: str | Path, backend: str = "auto", num_threads: int = 1) -> ExportedPolicy:
    """Load an export (its folder, ``policy.json``, ``policy.pt2``, ``policy.pt`` or
    ``policy.onnx``) and check it.

    ``backend``: ``auto``, ``pt2`` (torch.export), ``torchscript`` or ``onnx`` (ONNX Runtime).
    ``auto`` takes the file named (``.pt2``, ``.pt``; ``.onnx`` where ONNX Runtime is installed);
    for the folder or the contract, ONNX Runtime if installed and exported, else torch.export, else
    TorchScript (exports written before torch.export have no ``.pt2``). Raises ValueError when the
    JSON contract, the contract embedded in the policy file, this library's layout and joint order,
    and the graph's real input/output sizes disagree.
    """
    path = Path(path)
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    cpath = _contract_path(path)
    if not cpath.is_file():
        raise ValueError(f"no policy contract at {cpath} (export writes policy.json beside the policy)")
    contract = PolicyContract.load(cpath).validate()
    if backend == "auto":
        backend = _auto_backend(path, contract)
    if backend not in contract.files:
        raise ValueError(f"{cpath} lists no {backend} file (files: {contract.files})")
    fpath = cpath.parent / contract.files[backend]
    if not fpath.is_file():
        raise ValueError(f"policy file {fpath} named in {cpath} does not exist")
    if backend == "onnx":
        embedded, run, in_dim, out_dim = _open_onnx(fpath, num_threads)
    elif backend == "pt2":
        embedded, run, in_dim, out_dim = _open_pt2(fpath, contract.obs_dim)
    else:
        embedded, run, in_dim, out_dim = _open_torchscript(fpath, contract.obs_dim, num_threads)
    if embedded is None:
        raise ValueError(f"{fpath} carries no embedded contract ({CONTRACT_KEY}); re-export it")
    emb = PolicyContract.from_dict(json.loads(embedded))
    for key in ("obs_dim", "frame_dim", "history_length", "terms", "action_dim", "joint_names",
                "sdk_to_model", "default_joint_pos", "action_scales", "corridor_obs",
                "corridor_order", "corridor_inset", "obs_clip"):
        if getattr(emb, key) != getattr(contract, key):
            raise ValueError(f"{fpath} was exported with {key} = {getattr(emb, key)!r} but {cpath} "
                             f"says {getattr(contract, key)!r}: policy and contract do not match")
    if in_dim != contract.obs_dim or out_dim != contract.action_dim:
        raise ValueError(f"{fpath} maps {in_dim} inputs to {out_dim} outputs; the contract needs "
                         f"{contract.obs_dim} -> {contract.action_dim}")
    return ExportedPolicy(contract, backend, run, fpath)


def _auto_backend(path: Path, contract: PolicyContract) -> str:
    """The backend ``load_exported(backend="auto")`` reads ``path`` with."""
    by_suffix = {".pt2": "pt2", ".pt": "torchscript"}
    if path.suffix in by_suffix:
        return by_suffix[path.suffix]
    if path.suffix == ".onnx" or "onnx" in contract.files:
        try:
            import onnxruntime  # noqa: F401
            return "onnx"
        except ImportError:
            pass
    return "pt2" if "pt2" in contract.files else "torchscript"


def _open_pt2(fpath: Path, obs_dim: int):
    import torch
    extra = {f"{CONTRACT_KEY}.json": ""}
    program = torch.export.load(str(fpath), extra_files=extra)
    # the program's one user input carries its traced shape (batch symbolic, features fixed)
    names = set(program.graph_signature.user_inputs)
    shapes = [n.meta["val"].shape for n in program.graph.nodes
              if n.op == "placeholder" and n.name in names and "val" in n.meta]
    in_dim = int(shapes[0][-1]) if len(shapes) == 1 and len(shapes[0]) == 2 else -1
    max_batch = _batch_bound(program, shapes[0][0]) if in_dim > 0 else None
    return (_embedded(extra),) + _torch_runner(program.module(), fpath, in_dim, obs_dim,
                                               max_batch)


def _batch_bound(program, batch) -> int | None:
    """The largest batch an ExportedProgram accepts: the upper bound of its input's symbolic first
    dimension (None where the dimension is static or unbounded)."""
    import math
    node = getattr(batch, "node", None)
    bound = program.range_constraints.get(node.expr) if node is not None else None
    if bound is None or not math.isfinite(float(bound.upper)):
        return None
    return int(bound.upper)


def _open_onnx(fpath: Path, num_threads: int):
    import onnxruntime as ort
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(num_threads)
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(fpath), sess_options=opts, providers=["CPUExecutionProvider"])
    inp, outp = sess.get_inputs(), sess.get_outputs()
    if len(inp) != 1 or len(outp) != 1 or inp[0].name != ONNX_INPUT or outp[0].name != ONNX_OUTPUT:
        raise ValueError(f"{fpath}: expected one input {ONNX_INPUT!r} and one output "
                         f"{ONNX_OUTPUT!r}, got {[i.name for i in inp]} -> {[o.name for o in outp]}")
    in_dim, out_dim = inp[0].shape[-1], outp[0].shape[-1]
    embedded = sess.get_modelmeta().custom_metadata_map.get(CONTRACT_KEY)

    def run(x: np.ndarray) -> np.ndarray:
        return sess.run([ONNX_OUTPUT], {ONNX_INPUT: x})[0]
    return embedded, run, in_dim, out_dim


def _open_torchscript(fpath: Path, obs_dim: int, num_threads: int):
    import torch
    extra = {f"{CONTRACT_KEY}.json": ""}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(fpath), map_location="cpu", _extra_files=extra).eval()
    # the input size of the first Linear weight (out, in); a traced MLP has no other record
    weights = [p for n, p in module.named_parameters() if n.endswith("weight") and p.ndim == 2]
    in_dim = int(weights[0].shape[1]) if weights else -1
    del num_threads  # torch's thread count is process-wide; set it with torch.set_num_threads
    return (_embedded(extra),) + _torch_runner(module, fpath, in_dim, obs_dim)


def _embedded(extra: dict) -> str | None:
    """The contract text a torch file carried in its extra files (None where it carried none)."""
    text = extra[f"{CONTRACT_KEY}.json"] or None
    return text.decode() if isinstance(text, bytes) else text


def _torch_runner(module, fpath: Path, in_dim: int, obs_dim: int, max_batch: int | None = None):
    """(run, in_dim, out_dim) of a loaded torch module: its output size from one forward pass of
    zeros (-1 where the input size is not the contract's or the pass fails), and ``run`` mapping
    (B, obs_dim) float32 to actions, refusing a batch above ``max_batch`` by name."""
    import torch
    with torch.no_grad():
        try:
            out_dim = int(module(torch.zeros(1, obs_dim)).shape[-1]) if in_dim == obs_dim else -1
        except (RuntimeError, AssertionError):
            out_dim = -1

    def run(x: np.ndarray) -> np.ndarray:
        if max_batch is not None and x.shape[0] > max_batch:
            raise ValueError(f"batch of {x.shape[0]} observations; {fpath.name} was exported for "
                             f"batches of 1 to {max_batch}: split the batch")
        with torch.no_grad():
            return module(torch.from_numpy(x)).numpy()
    return run, in_dim, out_dim
