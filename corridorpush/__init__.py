"""corridorpush: collision-free box pushing for the Unitree Go2 inside safe corridors.

    import corridorpush as cp       # or: import corridorpush.Sim (then corridorpush.Sim is the class)
    sim = cp.Sim(cp.SimConfig(), num_envs=16, device="cpu")
    obs = sim.reset()
    out = sim.step(actions)   # (16, 12) float32 torch tensor on the sim's device
    policy, cfg = cp.pretrained()   # the shipped policy and the SimConfig it was trained with
"""

from __future__ import annotations

import importlib.abc as _abc
import importlib.util as _util
import os as _os
import sys as _sys

# Source checkout without `pip install`: the folders kernels/ and robots/ at the repository root are
# the subpackages corridorpush.kernels and corridorpush.robots (pyproject maps them when installed).
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")) and \
        _os.path.isfile(_os.path.join(_root, "kernels", "__init__.py")) and _root not in __path__:
    __path__.append(_root)

from .config import (COST_NAMES, PRESETS, REWARD_NAMES, CorridorConfig, CostConfig,
                     ObservationConfig, RandomizationConfig, RewardConfig, SimConfig,
                     TerrainConfig, TrainConfig, preset)
from .env import Observation, StepResult, VecEnv

__version__ = "0.1.0"

__all__ = ["Sim", "SimConfig", "TrainConfig", "ObservationConfig", "RewardConfig", "CostConfig",
           "RandomizationConfig", "CorridorConfig", "TerrainConfig", "PRESETS", "preset",
           "REWARD_NAMES", "COST_NAMES", "Observation", "StepResult", "VecEnv", "pretrained"]


def _sim_class():
    # Sim imports warp and newton: loaded on first use so `import corridorpush` stays light
    from .sim import Sim

    return Sim


class _SimImport(_abc.MetaPathFinder, _abc.Loader):
    """Lets ``import corridorpush.Sim`` (the way notebooks write it) bind ``corridorpush.Sim`` to the
    Sim class. There is no submodule of that name (``sim.py`` holds the class; a ``Sim.py`` beside it
    would clash on case-insensitive file systems), so this finder answers for that one name and
    hands the import system the class itself, loaded on first use like ``cp.Sim``."""

    def find_spec(self, fullname, path=None, target=None):
        return _util.spec_from_loader(fullname, self) if fullname == __name__ + ".Sim" else None

    def create_module(self, spec):
        return _sim_class()

    def exec_module(self, module):
        # the class is complete; take back the module attributes the import system gave it
        for attr in ("__spec__", "__loader__", "__package__"):
            if attr in vars(module):
                delattr(module, attr)


# one finder, also after importlib.reload (which makes a new _SimImport class: drop the old one's)
_sys.meta_path[:] = [f for f in _sys.meta_path
                     if not (type(f).__name__ == "_SimImport" and type(f).__module__ == __name__)]
_sys.meta_path.insert(0, _SimImport())   # ahead of the path finders: the name is ours


def __getattr__(name):
    if name == "Sim":
        return _sim_class()
    if name == "pretrained":   # torch only, no Warp
        from .learn.checkpoint import pretrained

        return pretrained
    raise AttributeError(f"module 'corridorpush' has no attribute {name!r}")
