"""Named presets (Full, NoC, NoA), config files next to checkpoints, command-line overrides.

Re-exported by :mod:`corridorpush.config`; import from there.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from .config import REWARD_NAMES, SimConfig, TrainConfig


def full(**overrides) -> SimConfig:
    """The paper's full model: all observations, all rewards."""
    return dataclasses.replace(SimConfig(), **overrides)


def noc(**overrides) -> SimConfig:
    """NoC ablation: corridor vertex observation masked (*masked = 0)."""
    base = SimConfig(**overrides)
    return dataclasses.replace(base, obs=dataclasses.replace(base.obs, corridor_obs=False))


AUX_REWARDS = tuple(n for n in REWARD_NAMES
                    if n.startswith("r") and n not in ("r1_nav_obj", "r3_nav_robot"))
"""The paper's auxiliary navigation rewards r_2, r_4..r_11, which NoA sets to 0."""


def noa(**overrides) -> SimConfig:
    """NoA ablation: no auxiliary navigation rewards (:data:`AUX_REWARDS` set to 0)."""
    base = SimConfig(**overrides)
    aux = {n: 0.0 for n in AUX_REWARDS}
    return dataclasses.replace(base, reward=dataclasses.replace(base.reward, **aux))


PRESETS = {"full": full, "noc": noc, "noa": noa}


def variant_of(sim: SimConfig) -> str | None:
    """Which of the paper's three models a config trains or runs: "noc" (corridor vertices
    masked), "noa" (every :data:`AUX_REWARDS` weight 0), "full" (neither); None where it is
    neither of them (both ablations at once, or only some auxiliary rewards off). What a
    model's Table XI is compared with when its name is not the preset's."""
    aux = [getattr(sim.reward, n) for n in AUX_REWARDS]
    no_aux, all_aux = all(w == 0 for w in aux), all(w != 0 for w in aux)
    if sim.obs.corridor_obs:
        return "full" if all_aux else "noa" if no_aux else None
    return "noc" if all_aux else None


def preset(name: str, **overrides) -> SimConfig:
    if name not in PRESETS:
        raise ValueError(f"preset = {name!r}; allowed: {', '.join(PRESETS)}")
    return PRESETS[name](**overrides)


def save_configs(path: str | Path, sim: SimConfig, train: TrainConfig | None = None,
                 extra: dict | None = None) -> None:
    data = {"sim": sim.to_dict(), "train": train.to_dict() if train else None, **(extra or {})}
    Path(path).write_text(json.dumps(data, indent=2))


def load_configs(path: str | Path) -> tuple[SimConfig, TrainConfig | None]:
    data = json.loads(Path(path).read_text())
    sim = SimConfig.from_dict(data["sim"])
    train = TrainConfig.from_dict(data["train"]) if data.get("train") else None
    return sim, train


def apply_overrides(cfg, overrides: list[str]):
    """Apply ``a.b.c=value`` strings (values parsed as JSON, else kept as strings; ``True`` and
    ``False`` are bools too). The config's ``validate`` then refuses a value of the wrong kind."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like section.field=value")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        parts = key.split(".")
        obj = cfg
        for p in parts[:-1]:
            if not hasattr(obj, p):
                raise ValueError(f"override {key!r}: no section {p!r}")
            obj = getattr(obj, p)
        if not hasattr(obj, parts[-1]):
            raise ValueError(f"override {key!r}: no field {parts[-1]!r}")
        if isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        if isinstance(getattr(obj, parts[-1]), bool) and raw in ("True", "False"):
            value = raw == "True"   # Python spelling of a bool; other strings fail validation
        setattr(obj, parts[-1], value)
    return cfg
