"""The policy contract: what an exported policy expects and produces (observation layout, action
scaling, joint order, control rate, PD gains, leg kinematics), written as ``policy.json`` beside
the policy files and embedded in each of them.

NumPy-only (torch is not imported), so that :mod:`~corridorpush.deploy.obs_builder` reads
contracts on the robot.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ACTOR_FRAME_DIM, ACTOR_TERMS, SimConfig

CONTRACT_FORMAT = "corridorpush-policy-contract"
CONTRACT_VERSION = 1
CONTRACT_KEY = "corridorpush_contract"
"""Name of the embedded contract: torch.export / TorchScript extra file ``{key}.json``, ONNX
metadata key."""
ONNX_INPUT, ONNX_OUTPUT = "obs", "actions"
ONNX_OPSET = 17
FORMATS = ("pt2", "torchscript", "onnx")
"""What :func:`export_policy` writes: ``pt2`` (torch.export), ``torchscript``, ``onnx``."""
FILES = {"pt2": "policy.pt2", "torchscript": "policy.pt", "onnx": "policy.onnx"}
BACKENDS = ("auto",) + FORMATS
MAX_BATCH = 65536
"""Largest batch the torch.export program accepts (its dynamic batch dimension's bound)."""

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


def _contract_path(path: Path) -> Path:
    if path.is_dir():
        return path / "policy.json"
    if path.suffix in (".pt2", ".pt", ".onnx"):
        return path.with_suffix(".json")
    return path


def is_export(path: str | Path) -> bool:
    """True if ``path`` names an export (its folder, ``policy.json``, ``policy.pt2``,
    ``policy.pt`` or ``policy.onnx``): the contract it points to exists and carries the
    contract's format tag. A learner checkpoint, or a shipped ``full.pt`` beside its
    ``full.json`` notes, is not one."""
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
