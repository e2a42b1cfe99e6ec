"""Robot model files: the Unitree Go2 MJCF and the names and limits the simulator needs from it.

``go2.xml`` is the single source of truth; everything numeric here (joint ranges, effort and
velocity limits, masses) is parsed from it with the standard library, so the file and the code
cannot drift apart.

Orders
------
* Model (tree) order, used everywhere in corridorpush (``joint_q`` after the free joint, actions,
  observations): legs ``FL, FR, RL, RR``, each ``hip, thigh, calf``. See :data:`JOINT_NAMES`.
* Unitree SDK order (``LowCmd.motor_cmd`` / ``LowState.motor_state``; also menagerie's actuator
  list): legs ``FR, FL, RR, RL``, each ``hip, thigh, calf``. See :data:`SDK_JOINT_NAMES`.

Conversion is a gather with NumPy fancy indexing::

    q_model = q_sdk[SDK_TO_MODEL]     # SDK-ordered (..., 12) -> model-ordered
    q_sdk = q_model[MODEL_TO_SDK]     # model-ordered (..., 12) -> SDK-ordered

The two orders differ by swapping the left and right leg of each pair (FL <-> FR, RL <-> RR), an
involution, so both index lists are the same permutation ``[3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8]``.
"""

from __future__ import annotations

import dataclasses
import pathlib
import xml.etree.ElementTree as ET

import numpy as np

GO2_XML: pathlib.Path = pathlib.Path(__file__).resolve().with_name("go2.xml")
"""Path of the Go2 MJCF (no actuators; explicit PD torques go through ``control.joint_f``)."""

LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
"""Leg names in model tree order."""

JOINT_KINDS: tuple[str, ...] = ("hip", "thigh", "calf")
"""Joints of one leg, root to tip: hip (hinge about x), thigh and calf (hinges about y)."""

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}_joint" for leg in LEGS for kind in JOINT_KINDS)
"""The 12 actuated joints in model tree order (FL hip, thigh, calf, FR ..., RL ..., RR ...)."""

SDK_ORDER: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Leg order of the Unitree SDK motor arrays (and of menagerie's actuators)."""

SDK_JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}_joint" for leg in SDK_ORDER for kind in JOINT_KINDS)
"""The 12 joints in Unitree SDK order."""

SDK_TO_MODEL: tuple[int, ...] = tuple(SDK_JOINT_NAMES.index(name) for name in JOINT_NAMES)
"""``q_model = q_sdk[SDK_TO_MODEL]``: entry i is the SDK index of model joint i."""

MODEL_TO_SDK: tuple[int, ...] = tuple(JOINT_NAMES.index(name) for name in SDK_JOINT_NAMES)
"""``q_sdk = q_model[MODEL_TO_SDK]``: entry i is the model index of SDK joint i."""

BODY_NAMES: tuple[str, ...] = ("trunk",) + tuple(
    f"{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS
)
"""The 13 bodies in tree order: trunk (the floating base), then hip, thigh, calf of each leg."""

BASE_GEOMS: tuple[str, ...] = ("trunk_collision", "head_upper", "head_lower")
"""Collision geoms of the trunk body (box, head cylinder, head sphere)."""

HIP_GEOMS: tuple[str, ...] = tuple(f"{leg}_hip_collision" for leg in LEGS)
"""Hip cylinders, one per leg, model leg order."""

THIGH_GEOMS: tuple[str, ...] = tuple(f"{leg}_thigh_collision" for leg in LEGS)
"""Thigh boxes, one per leg, model leg order."""

CALF_GEOMS: tuple[str, ...] = tuple(f"{leg}_calf_{part}" for leg in LEGS for part in ("upper", "lower"))
"""Calf capsules, upper then lower for each leg, model leg order (8 names)."""

FOOT_GEOMS: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
"""Foot spheres (r = 0.022 m, at (-0.002, 0, -0.213) m in the calf frame), model leg order."""

COLLISION_GEOMS: tuple[str, ...] = BASE_GEOMS + tuple(
    g for i in range(len(LEGS)) for g in (HIP_GEOMS[i], THIGH_GEOMS[i], *CALF_GEOMS[2 * i:2 * i + 2],
                                         FOOT_GEOMS[i])
)
"""All 23 collision geoms in the file's order."""

IMU_SITE: str = "imu"
"""Site at the IMU position in the trunk frame."""


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Limits of the 12 actuated joints, model tree order (:data:`JOINT_NAMES`), float64 (12,)."""

    lower: np.ndarray
    """Position lower limits [rad]."""
    upper: np.ndarray
    """Position upper limits [rad]."""
    effort: np.ndarray
    """Torque limits |tau| <= effort [N m]."""
    velocity: np.ndarray
    """Speed limits |qdot| <= velocity [rad/s]."""


def _read_root(path: str | pathlib.Path) -> ET.Element:
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"path = {str(path)!r} is not a file; expected an MJCF file such as {GO2_XML}")
    root = ET.parse(path).getroot()
    if root.tag != "mujoco":
        raise ValueError(f"path = {str(path)!r} is not MJCF: root element is <{root.tag}>, "
                         "allowed: <mujoco>")
    return root


def _floats(text: str, what: str, count: int | None) -> np.ndarray:
    """Parse whitespace-separated floats from an attribute value; ``count`` None accepts any number."""
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{what} = {text!r} is not a list of numbers") from None
    if count is not None and values.shape != (count,):
        raise ValueError(f"{what} = {text!r} has {values.size} values, allowed: exactly {count}")
    return values


def _numerics(root: ET.Element) -> dict[str, np.ndarray]:
    """All ``<custom><numeric name= data=>`` entries of the file."""
    out = {}
    for num in root.iter("numeric"):
        name = num.get("name", "")
        out[name] = _floats(num.get("data", ""), f"numeric {name!r} data", None)
    return out


def joint_limits(path: str | pathlib.Path = GO2_XML) -> JointLimits:
    """Joint limits parsed from the MJCF at ``path`` (default :data:`GO2_XML`).

    ``lower``/``upper`` come from each joint's ``range`` [rad]; ``effort`` [N m] and ``velocity``
    [rad/s] from the ``<numeric name="{joint}_effort_limit">`` / ``"{joint}_velocity_limit"``
    entries. Each effort entry must equal the joint's symmetric ``actuatorfrcrange`` (what Newton's
    importer reads into ``model.joint_effort_limit``); a mismatch raises ``ValueError``.
    """
    root = _read_root(path)
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise ValueError(f"path = {str(path)!r} has no <worldbody>")
    joints = {j.get("name"): j for j in worldbody.iter("joint")}
    hinge_names = [n for n, j in joints.items() if j.get("type", "hinge") == "hinge"]
    if tuple(hinge_names) != JOINT_NAMES:
        raise ValueError(f"hinge joints of {path} are {hinge_names}; "
                         f"expected {list(JOINT_NAMES)} (tree order)")
    numerics = _numerics(root)
    lower, upper, effort, velocity = (np.zeros(len(JOINT_NAMES)) for _ in range(4))
    for i, name in enumerate(JOINT_NAMES):
        j = joints[name]
        if j.get("range") is None or j.get("actuatorfrcrange") is None:
            raise ValueError(f"joint {name!r} in {path} needs both 'range' and 'actuatorfrcrange'")
        lower[i], upper[i] = _floats(j.get("range"), f"joint {name!r} range", 2)
        if not lower[i] < upper[i]:
            raise ValueError(f"joint {name!r} range = {j.get('range')!r}; allowed: lower < upper")
        frc = _floats(j.get("actuatorfrcrange"), f"joint {name!r} actuatorfrcrange", 2)
        for kind, arr in (("effort", effort), ("velocity", velocity)):
            key = f"{name}_{kind}_limit"
            if key not in numerics or numerics[key].shape != (1,):
                raise ValueError(f"{path} needs one <numeric name={key!r} data='value'/> entry")
            arr[i] = numerics[key][0]
            if not arr[i] > 0.0:
                raise ValueError(f"numeric {key!r} = {arr[i]}; allowed: > 0")
        if not (frc[0] == -effort[i] and frc[1] == effort[i]):
            raise ValueError(f"joint {name!r} actuatorfrcrange = {j.get('actuatorfrcrange')!r} disagrees "
                             f"with numeric {name}_effort_limit = {effort[i]}; allowed: -e e with e equal")
    return JointLimits(lower=lower, upper=upper, effort=effort, velocity=velocity)


def body_masses(path: str | pathlib.Path = GO2_XML) -> dict[str, float]:
    """Mass [kg] of each body's ``<inertial>`` in the MJCF at ``path``, keyed by body name."""
    root = _read_root(path)
    out = {}
    for body in root.iter("body"):  # bodies only occur under <worldbody>
        inertial = body.find("inertial")
        if inertial is None or inertial.get("mass") is None:
            raise ValueError(f"body {body.get('name')!r} in {path} has no <inertial mass=...>")
        mass = _floats(inertial.get("mass"), f"body {body.get('name')!r} inertial mass", 1)[0]
        if not mass > 0.0:
            raise ValueError(f"body {body.get('name')!r} mass = {mass}; allowed: > 0")
        out[body.get("name")] = float(mass)
    return out


def total_mass(path: str | pathlib.Path = GO2_XML) -> float:
    """Total robot mass [kg]: sum of the ``<inertial>`` masses of all bodies (15.206408 for Go2)."""
    return float(sum(body_masses(path).values()))


__all__ = [
    "GO2_XML", "LEGS", "JOINT_KINDS", "JOINT_NAMES", "SDK_ORDER", "SDK_JOINT_NAMES", "SDK_TO_MODEL",
    "MODEL_TO_SDK", "BODY_NAMES", "BASE_GEOMS", "HIP_GEOMS", "THIGH_GEOMS", "CALF_GEOMS", "FOOT_GEOMS",
    "COLLISION_GEOMS", "IMU_SITE", "JointLimits", "joint_limits", "body_masses", "total_mass",
]
