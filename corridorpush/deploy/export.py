"""Export the actor (observation normaliser folded in) as TorchScript and ONNX, with a JSON contract.

An export folder holds three files::

    policy.json   the contract (PolicyContract): observation layout, action scaling, joint order,
                  control rate, PD gains, leg kinematics for the observation builder
    policy.pt     TorchScript: raw (B, 690) actor history -> (B, 12) mean action, model joint order
    policy.onnx   the same graph for ONNX Runtime (input "obs", output "actions", dynamic batch)

The exported graph is ``actor(normaliser(obs))``: ``(obs - mean) / (sqrt(var) + eps)`` then the
MLP, so the deployment side feeds the raw scaled observation of :class:`ObservationBuilder` and
never sees the normaliser's statistics. Both policy files also carry the contract (TorchScript
extra file / ONNX metadata), and :func:`load_exported` refuses a policy whose contract, input or
output size, or joint order disagrees with the JSON beside it or with this library.

Torch is imported lazily so that :mod:`~corridorpush.deploy.obs_builder` (which reads contracts)
stays NumPy-only on the robot.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ACTOR_FRAME_DIM, ACTOR_TERMS, SimConfig

CONTRACT_FORMAT = "corridorpush-policy-contract"
CONTRACT_VERSION = 1
CONTRACT_KEY = "corridorpush_contract"
"""Name of the embedded contract: TorchScript extra file ``{key}.json``, ONNX metadata key."""
ONNX_INPUT, ONNX_OUTPUT = "obs", "actions"
ONNX_OPSET = 17

FRAMES = {
    "world": "UWB/world frame, z up; env-local in the Sim. Robot, box, goal and corridor are "
             "given in it.",
    "base": "trunk frame: x forward, y left, z up, origin at the trunk origin",
    "heading": "world rotated by the base yaw psi = atan2(R[1,0], R[0,0]) only, origin at the "
               "robot base: v_heading = Rz(-psi) v_world",
    "imu_quat": "(w, x, y, z) base orientation in the world frame (Unitree SDK order)",
    "history": "time-major, oldest frame first, newest last; cleared to zeros at reset",
    "last_action": "the action applied in the step just taken (a_{t-1} of the next query); 0 "
                   "after reset",
}


@dataclass
class PolicyContract:
    """What a deployed policy expects and produces. Joint arrays are in **model order**
    (``joint_names``: FL, FR, RL, RR x hip, thigh, calf); ``sdk_to_model`` / ``model_to_sdk``
    convert from / to the Unitree SDK order (FR, FL, RR, RL): ``q_model = q_sdk[sdk_to_model]``,
    ``q_sdk = q_model[model_to_sdk]``."""

    obs_dim: int
    frame_dim: int
    history_length: int
    terms: list[dict[str, Any]]
    """Frame layout, Table I order: ``{name, dim, scale, noise, start}``; value = raw * scale."""
    corridor_obs: bool
    """False: the 8 corridor values are 0 (NoC policy)."""
    obs_clip: float
    """Every scaled value is clipped to +-obs_clip."""
    action_dim: int
    action_scale: float
    hip_scale_reduction: float
    action_scales: list[float]
    """Per joint: target = default_joint_pos + action_scales * action [rad]."""
    default_joint_pos: list[float]
    joint_names: list[str]
    sdk_joint_names: list[str]
    sdk_to_model: list[int]
    model_to_sdk: list[int]
    control_rate_hz: float
    physics_dt: float
    decimation: int
    kp: float
    """Nominal PD stiffness [N m/rad] (middle of the randomised range)."""
    kd: float
    """Nominal PD damping [N m s/rad]."""
    effort_limit: list[float]
    """|tau| clip of the PD law [N m]: tau = clip(kp (target - q) - kd qdot)."""
    goal_tolerance: float
    """Box within this distance of a local goal switches to the next corridor [m]."""
    fall_height: float
    fall_tilt: float
    kinematics: dict[str, Any]
    """Leg chains for the front-feet term (LegKinematics.to_dict)."""
    corridor_order: str = "given"
    """Which corridor vertex comes first: "push" (rotated so that edge 0 is on the right of the push
    direction box -> local goal, ObservationConfig.corridor_order) or "given" (as the planner lists
    them; contracts written before the field existed)."""
    corridor_inset: float = 0.0
    """The builder shrinks the corridor by this much on every side before the policy sees it [m]
    (ObservationConfig.corridor_inset); 0 in contracts written before the field existed."""
    history_order: str = "oldest_first"
    joint_order: str = "model"
    frames: dict[str, str] = field(default_factory=lambda: dict(FRAMES))
    files: dict[str, str] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    sim_config: dict[str, Any] | None = None
    format: str = CONTRACT_FORMAT
    version: int = CONTRACT_VERSION

    # ------------------------------------------------------------------ helpers
    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """PD targets (12,) [rad], model order: q0 + action_scales * a."""
        return np.asarray(self.default_joint_pos) + np.asarray(self.action_scales) * action

    def validate(self) -> "PolicyContract":
        """Raise ValueError if this contract does not describe what this library builds."""
        from ..robots import JOINT_NAMES, SDK_JOINT_NAMES
        if self.format != CONTRACT_FORMAT or self.version != CONTRACT_VERSION:
            raise ValueError(f"contract format {self.format!r} v{self.version}; this library reads "
                             f"{CONTRACT_FORMAT!r} v{CONTRACT_VERSION}")
        want = [(n, d) for n, d, _, _ in ACTOR_TERMS]
        got = [(t.get("name"), t.get("dim")) for t in self.terms]
        if got != want:
            raise ValueError(f"contract observation terms {got} differ from config.ACTOR_TERMS "
                             f"{want} (order and dims must match)")
        start = 0
        for t in self.terms:
            if t.get("start") != start or not math.isfinite(float(t.get("scale", math.nan))):
                raise ValueError(f"contract term {t.get('name')!r}: start {t.get('start')} (expected "
                                 f"{start}) or scale {t.get('scale')!r} is invalid")
            start += t["dim"]
        if self.frame_dim != ACTOR_FRAME_DIM or start != self.frame_dim:
            raise ValueError(f"contract frame_dim = {self.frame_dim}; the terms add up to {start}, "
                             f"this library's frame has {ACTOR_FRAME_DIM}")
        if not 1 <= self.history_length <= 100 or self.obs_dim != self.frame_dim * self.history_length:
            raise ValueError(f"contract obs_dim = {self.obs_dim} must equal frame_dim "
                             f"{self.frame_dim} x history_length {self.history_length} (1..100)")
        if self.corridor_order not in ("push", "given"):
            raise ValueError(f"contract corridor_order {self.corridor_order!r}; allowed: 'push', "
                             "'given'")
        if not 0.0 <= float(self.corridor_inset) <= 0.2:
            raise ValueError(f"contract corridor_inset = {self.corridor_inset}; allowed range "
                             "[0, 0.2] m")
        if self.history_order != "oldest_first" or self.joint_order != "model":
            raise ValueError(f"contract history_order {self.history_order!r} / joint_order "
                             f"{self.joint_order!r}; allowed: 'oldest_first' / 'model'")
        if list(self.joint_names) != list(JOINT_NAMES):
            raise ValueError(f"contract joint_names {list(self.joint_names)} differ from the model "
                             f"order {list(JOINT_NAMES)}")
        if list(self.sdk_joint_names) != list(SDK_JOINT_NAMES):
            raise ValueError(f"contract sdk_joint_names {list(self.sdk_joint_names)} differ from "
                             f"the Unitree SDK order {list(SDK_JOINT_NAMES)}")
        s2m = [list(self.sdk_joint_names).index(n) for n in self.joint_names]
        m2s = [list(self.joint_names).index(n) for n in self.sdk_joint_names]
        if list(self.sdk_to_model) != s2m or list(self.model_to_sdk) != m2s:
            raise ValueError(f"contract sdk_to_model {self.sdk_to_model} / model_to_sdk "
                             f"{self.model_to_sdk} do not match the joint names ({s2m} / {m2s})")
        for name in ("action_scales", "default_joint_pos", "effort_limit"):
            v = getattr(self, name)
            if len(v) != self.action_dim or not all(math.isfinite(float(x)) for x in v):
                raise ValueError(f"contract {name} needs {self.action_dim} finite values, got {v}")
        if self.action_dim != len(JOINT_NAMES):
            raise ValueError(f"contract action_dim = {self.action_dim}; the Go2 has "
                             f"{len(JOINT_NAMES)} joints")
        if not (self.control_rate_hz > 0 and self.physics_dt > 0 and self.decimation >= 1
                and abs(self.control_rate_hz * self.physics_dt * self.decimation - 1.0) < 1e-6):
            raise ValueError(f"contract control_rate_hz {self.control_rate_hz} must equal "
                             f"1 / (physics_dt {self.physics_dt} x decimation {self.decimation})")
        if not self.obs_clip > 0:
            raise ValueError(f"contract obs_clip = {self.obs_clip}; allowed (0, inf)")
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PolicyContract":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        missing = sorted(f.name for f in dataclasses.fields(cls)
                         if f.name not in d and f.default is dataclasses.MISSING
                         and f.default_factory is dataclasses.MISSING)
        if unknown or missing:
            raise ValueError(f"policy contract: unknown keys {unknown}, missing keys {missing}")
        return cls(**d)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> "PolicyContract":
        return cls.from_dict(json.loads(Path(path).read_text()))


def contract_from_config(cfg: SimConfig, xml: str | Path | None = None,
                         source: dict[str, Any] | None = None) -> PolicyContract:
    """The contract of a policy trained with ``cfg`` on the robot ``xml`` (default go2.xml)."""
    from ..robots import GO2_XML, JOINT_NAMES, SDK_JOINT_NAMES, MODEL_TO_SDK, SDK_TO_MODEL, joint_limits
    from .kinematics import LegKinematics
    cfg.validate()
    xml = Path(xml) if xml is not None else GO2_XML
    terms, start = [], 0
    for name, dim, scale, noise in ACTOR_TERMS:
        terms.append({"name": name, "dim": dim, "scale": scale, "noise": noise, "start": start})
        start += dim
    # hips are joints 0, 3, 6, 9 (model order): scale * hip_scale_reduction
    scales = [cfg.action_scale * (cfg.hip_scale_reduction if j % 3 == 0 else 1.0)
              for j in range(12)]
    return PolicyContract(
        obs_dim=ACTOR_FRAME_DIM * cfg.obs.history_length, frame_dim=ACTOR_FRAME_DIM,
        history_length=cfg.obs.history_length, terms=terms, corridor_obs=cfg.obs.corridor_obs,
        corridor_order=cfg.obs.corridor_order, corridor_inset=float(cfg.obs.corridor_inset),
        obs_clip=cfg.obs.clip, action_dim=12, action_scale=cfg.action_scale,
        hip_scale_reduction=cfg.hip_scale_reduction, action_scales=scales,
        default_joint_pos=[float(x) for x in cfg.default_joint_pos],
        joint_names=list(JOINT_NAMES), sdk_joint_names=list(SDK_JOINT_NAMES),
        sdk_to_model=list(SDK_TO_MODEL), model_to_sdk=list(MODEL_TO_SDK),
        control_rate_hz=1.0 / cfg.policy_dt, physics_dt=cfg.dt, decimation=cfg.decimation,
        kp=0.5 * (cfg.rand.kp[0] + cfg.rand.kp[1]), kd=0.5 * (cfg.rand.kd[0] + cfg.rand.kd[1]),
        effort_limit=joint_limits(xml).effort.tolist(), goal_tolerance=cfg.corridor.goal_tolerance,
        fall_height=cfg.fall_height, fall_tilt=cfg.fall_tilt,
        kinematics=LegKinematics.from_mjcf(xml, JOINT_NAMES).to_dict(),
        source=dict(source or {}),
        sim_config=json.loads(json.dumps(cfg.to_dict()))).validate()   # JSON-normal (lists)


# ----------------------------------------------------------------------------- export
def inference_module(actor, normalizer):
    """``actor(normalizer(obs))`` as one module (the learner's InferencePolicy), CPU, eval mode."""
    import copy

    from ..learn.modules import InferencePolicy
    pol = InferencePolicy(copy.deepcopy(actor).cpu(), copy.deepcopy(normalizer).cpu())
    return pol.eval()


def export_policy(policy, cfg: SimConfig | PolicyContract, out_dir: str | Path,
                  formats: tuple[str, ...] = ("torchscript", "onnx"),
                  source: dict[str, Any] | None = None) -> dict[str, Path]:
    """Write ``policy.json`` and the policy files under ``out_dir``.

    ``policy`` maps the raw (B, obs_dim) actor history to (B, 12) actions (normaliser included,
    e.g. :func:`inference_module`). Returns {"contract": ..., "torchscript": ..., "onnx": ...}.
    """
    import torch
    bad = sorted(set(formats) - {"torchscript", "onnx"})
    if bad or not formats:
        raise ValueError(f"formats = {formats!r}; allowed: 'torchscript', 'onnx' (one or both)")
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
    if "torchscript" in formats:
        contract.files["torchscript"] = "policy.pt"
    if "onnx" in formats:
        contract.files["onnx"] = "policy.onnx"
    text = json.dumps(contract.to_dict(), indent=2)
    if "torchscript" in formats:
        paths["torchscript"] = out / "policy.pt"
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript: deprecated, works
            traced = torch.jit.trace(policy, example, check_trace=True)
            torch.jit.save(traced, str(paths["torchscript"]),
                           _extra_files={f"{CONTRACT_KEY}.json": text})
    if "onnx" in formats:
        import onnx
        paths["onnx"] = out / "policy.onnx"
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
                      formats: tuple[str, ...] = ("torchscript", "onnx")) -> dict[str, Path]:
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


# ----------------------------------------------------------------------------- load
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


def _contract_path(path: Path) -> Path:
    if path.is_dir():
        return path / "policy.json"
    if path.suffix in (".pt", ".onnx"):
        return path.with_suffix(".json")
    return path


def is_export(path: str | Path) -> bool:
    """True if ``path`` names an export (its folder, ``policy.json``, ``policy.pt`` or
    ``policy.onnx``): the contract it points to exists and carries the contract's format tag. A
    learner checkpoint, or a shipped ``full.pt`` beside its ``full.json`` notes, is not one."""
    cpath = _contract_path(Path(path))
    if not cpath.is_file() or cpath.suffix != ".json":
        return False
    try:
        return json.loads(cpath.read_text()).get("format") == CONTRACT_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def export_config(path: str | Path) -> SimConfig | None:
    """The SimConfig an export was trained with (its contract's ``sim_config``), None if the
    contract carries none."""
    sim = PolicyContract.load(_contract_path(Path(path))).sim_config
    return SimConfig.from_dict(sim) if sim is not None else None


def load_exported(path: str | Path, backend: str = "auto", num_threads: int = 1) -> ExportedPolicy:
    """Load an export (its folder, ``policy.json``, ``policy.pt`` or ``policy.onnx``) and check it.

    ``backend``: ``auto`` (ONNX Runtime if installed and exported, else TorchScript), ``onnx`` or
    ``torchscript``. Raises ValueError when the JSON contract, the contract embedded in the policy
    file, this library's layout and joint order, and the graph's real input/output sizes disagree.
    """
    path = Path(path)
    if backend not in ("auto", "onnx", "torchscript"):
        raise ValueError(f"backend = {backend!r}; allowed: auto, onnx, torchscript")
    cpath = _contract_path(path)
    if not cpath.is_file():
        raise ValueError(f"no policy contract at {cpath} (export writes policy.json beside the policy)")
    contract = PolicyContract.load(cpath).validate()
    if backend == "auto":
        backend = "torchscript"
        if path.suffix == ".onnx" or (path.suffix != ".pt" and "onnx" in contract.files):
            try:
                import onnxruntime  # noqa: F401
                backend = "onnx"
            except ImportError:
                pass
    if backend not in contract.files:
        raise ValueError(f"{cpath} lists no {backend} file (files: {contract.files})")
    fpath = cpath.parent / contract.files[backend]
    if not fpath.is_file():
        raise ValueError(f"policy file {fpath} named in {cpath} does not exist")
    if backend == "onnx":
        embedded, run, in_dim, out_dim = _open_onnx(fpath, num_threads)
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
    embedded = extra[f"{CONTRACT_KEY}.json"] or None
    if isinstance(embedded, bytes):
        embedded = embedded.decode()
    # the input size of the first Linear weight (out, in); a traced MLP has no other record
    weights = [p for n, p in module.named_parameters() if n.endswith("weight") and p.ndim == 2]
    in_dim = int(weights[0].shape[1]) if weights else -1
    with torch.no_grad():
        try:
            out_dim = int(module(torch.zeros(1, obs_dim)).shape[-1]) if in_dim == obs_dim else -1
        except RuntimeError:
            out_dim = -1

    def run(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.from_numpy(x)).numpy()
    del num_threads  # torch's thread count is process-wide; set it with torch.set_num_threads
    return embedded, run, in_dim, out_dim
