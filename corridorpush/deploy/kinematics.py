"""Forward kinematics of the Go2's legs in plain NumPy, read from the robot MJCF.

:class:`LegKinematics` reads the leg chains (body origins, hinge axes, foot sphere centre) from
``robots/go2.xml`` once, or from the ``kinematics`` entry of an exported policy contract, and
evaluates the feet positions in the base frame (the actor's front-feet term,
:mod:`corridorpush.deploy.obs_builder`). Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

LEGS = ("FL", "FR", "RL", "RR")
"""Leg order of the model (tree order); joint i belongs to leg i // 3."""


# ----------------------------------------------------------------------------- quaternions (w, x, y, z)
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions, shape (..., 4)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit (w, x, y, z) quaternion: columns are the body axes in the
    parent frame, so ``v_parent = R @ v_body``."""
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: R = I + sin(a) K + (1 - cos(a)) K^2 with K the cross matrix of the unit axis."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def heading_yaw(rot: np.ndarray) -> float:
    """Yaw [rad] of the base x-axis projected on the ground: atan2(R[1,0], R[0,0]) (= ZYX yaw)."""
    return math.atan2(rot[1, 0], rot[0, 0])


# ----------------------------------------------------------------------------- leg kinematics
def _floats(text: str | None, n: int, what: str) -> np.ndarray:
    vals = np.array([float(t) for t in (text or "").split()], dtype=np.float64)
    if vals.shape != (n,):
        raise ValueError(f"{what}: expected {n} numbers, got {text!r}")
    return vals


class _MjcfDefaults:
    """Attribute lookup through MJCF default classes (``class`` / ``childclass``, nested defaults)."""

    def __init__(self, root: ET.Element):
        self.parent: dict[str, str | None] = {}
        self.attrs: dict[tuple[str, str], dict[str, str]] = {}
        for d in root.findall("default"):
            self._walk(d, None)

    def _walk(self, d: ET.Element, parent: str | None):
        name = d.get("class", "main")
        self.parent[name] = parent
        for child in d:
            if child.tag == "default":
                self._walk(child, name)
            else:
                self.attrs[(name, child.tag)] = dict(child.attrib)

    def get(self, elem: ET.Element, cls: str, key: str, fallback: str | None) -> str | None:
        if key in elem.attrib:
            return elem.attrib[key]
        c: str | None = elem.get("class", cls)
        while c is not None:
            v = self.attrs.get((c, elem.tag), {}).get(key)
            if v is not None:
                return v
            c = self.parent.get(c, None if c == "main" else "main")
        return fallback


def _body_frame(body: ET.Element, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(pos (3,), quat (4,) w x y z) of a body in its parent; only ``pos``/``quat`` are read."""
    for key in ("euler", "axisangle", "xyaxes", "zaxis"):
        if key in body.attrib:
            raise ValueError(f"{what}: orientation given as {key!r}; LegKinematics reads only "
                             "'quat' (write the MJCF body orientation as a quaternion)")
    pos = _floats(body.get("pos", "0 0 0"), 3, f"{what} pos")
    quat = _floats(body.get("quat", "1 0 0 0"), 4, f"{what} quat")
    return pos, quat / np.linalg.norm(quat)


@dataclass
class LegKinematics:
    """Forward kinematics of the four legs, base frame, origin at the trunk origin.

    ``chains[leg]`` is the list of bodies from the trunk (exclusive) to the body holding the foot
    (inclusive); each link is ``(pos (3,), quat (4,) w x y z, joint index in model order or -1,
    hinge position (3,), hinge axis (3,))`` in its parent's frame [m]. ``foot[leg]`` is the foot
    sphere centre in the last link's frame [m].
    """

    chains: dict[str, list[tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]]]
    foot: dict[str, np.ndarray]

    def foot_positions(self, q: np.ndarray, legs: tuple[str, ...] = LEGS) -> np.ndarray:
        """Foot sphere centres (len(legs), 3) [m] in the base frame, relative to the base origin,
        for joint angles ``q`` (12,) [rad] in model order."""
        q = np.asarray(q, dtype=np.float64)
        out = np.zeros((len(legs), 3))
        for i, leg in enumerate(legs):
            rot, pos = np.eye(3), np.zeros(3)
            for p, quat, j, jpos, axis in self.chains[leg]:
                # T_parent_link = Trans(p) Rot(quat) * [Trans(jpos) Rot(axis, q_j) Trans(-jpos)]
                pos = pos + rot @ p
                rot = rot @ quat_to_matrix(quat)
                if j >= 0:
                    r_j = axis_angle_matrix(axis, q[j])
                    pos = pos + rot @ (jpos - r_j @ jpos)
                    rot = rot @ r_j
            out[i] = pos + rot @ self.foot[leg]
        return out

    @classmethod
    def from_mjcf(cls, path: str | Path, joint_names: tuple[str, ...] | list[str]) -> "LegKinematics":
        """Read the leg chains from an MJCF file. ``joint_names`` (12,) in model order, three per
        leg of ``LEGS``; the foot is a geom or site named ``{leg}_foot`` or ``{leg}`` in the last
        body of the chain or below it, or a body named ``{leg}_foot``."""
        if len(joint_names) != 12:
            raise ValueError(f"joint_names needs 12 names (model order), got {len(joint_names)}")
        root = ET.parse(str(path)).getroot()
        defaults = _MjcfDefaults(root)
        world = root.find("worldbody")
        if world is None:
            raise ValueError(f"{path}: no <worldbody>")
        parent_of: dict[ET.Element, ET.Element] = {}
        cls_of: dict[ET.Element, str] = {}

        def walk(e: ET.Element, cls_name: str):
            for c in e:
                if c.tag == "body":
                    parent_of[c] = e
                    cls_of[c] = c.get("childclass", cls_name)
                    walk(c, cls_of[c])
        walk(world, "main")
        joint_body = {}
        for body in cls_of:
            for jt in body.findall("joint"):
                joint_body[jt.get("name")] = (body, jt)
        chains, foot = {}, {}
        for li, leg in enumerate(LEGS):
            names = joint_names[3 * li:3 * li + 3]
            missing = [n for n in names if n not in joint_body]
            if missing:
                raise ValueError(f"{path}: joints {missing} (model order {list(joint_names)}) "
                                 "not found")
            last = joint_body[names[-1]][0]
            trunk = joint_body[names[0]][0]
            trunk = parent_of[trunk]
            bodies = []
            b = last
            while b is not trunk:
                bodies.append(b)
                b = parent_of.get(b)
                if b is None or b is world:
                    raise ValueError(f"{path}: {names[-1]} is not below {names[0]}'s parent")
            links = []
            for body in reversed(bodies):
                p, quat = _body_frame(body, f"{path} body {body.get('name')}")
                j, jpos, axis = -1, np.zeros(3), np.array([0.0, 0.0, 1.0])
                hinges = [jt for jt in body.findall("joint") if jt.get("name") in names]
                if len(body.findall("joint")) != len(hinges) or len(hinges) > 1:
                    raise ValueError(f"{path} body {body.get('name')}: expected at most one of "
                                     f"the joints {list(names)} and no other joint")
                if hinges:
                    jt = hinges[0]
                    c = cls_of[body]
                    jtype = defaults.get(jt, c, "type", "hinge")
                    if jtype != "hinge":
                        raise ValueError(f"{path} joint {jt.get('name')}: type {jtype!r}, need hinge")
                    j = list(joint_names).index(jt.get("name"))
                    jpos = _floats(defaults.get(jt, c, "pos", "0 0 0"), 3, f"joint {j} pos")
                    axis = _floats(defaults.get(jt, c, "axis", "0 0 1"), 3, f"joint {j} axis")
                    axis = axis / np.linalg.norm(axis)
                links.append((p, quat, j, jpos, axis))
            foot_off = cls._find_foot(last, leg, defaults, cls_of, path)
            chains[leg], foot[leg] = links, foot_off
        return cls(chains, foot)

    @staticmethod
    def _find_foot(last: ET.Element, leg: str, defaults: _MjcfDefaults, cls_of, path) -> np.ndarray:
        """Foot centre in ``last``'s frame: searched in ``last`` and its descendant bodies."""
        wanted = (f"{leg}_foot", leg)

        def search(body: ET.Element, rot: np.ndarray, pos: np.ndarray):
            for tag in ("geom", "site"):
                for e in body.findall(tag):
                    if e.get("name") in wanted:
                        p = _floats(defaults.get(e, cls_of[body], "pos", "0 0 0"), 3,
                                    f"{tag} {e.get('name')} pos")
                        return pos + rot @ p
            for child in body.findall("body"):
                p, quat = _body_frame(child, f"{path} body {child.get('name')}")
                cpos, crot = pos + rot @ p, rot @ quat_to_matrix(quat)
                hit = search(child, crot, cpos)
                if hit is not None:
                    return hit
                if child.get("name") in wanted:
                    return cpos
            return None
        hit = search(last, np.eye(3), np.zeros(3))
        if hit is None:
            raise ValueError(f"{path}: no geom, site or body named {wanted[0]!r} or {wanted[1]!r} "
                             f"below {last.get('name')}")
        return hit

    def to_dict(self) -> dict[str, Any]:
        return {"legs": list(LEGS),
                "chains": {leg: [{"pos": p.tolist(), "quat": q.tolist(), "joint": int(j),
                                  "joint_pos": jp.tolist(), "axis": ax.tolist()}
                                 for p, q, j, jp, ax in self.chains[leg]] for leg in LEGS},
                "foot": {leg: self.foot[leg].tolist() for leg in LEGS}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "LegKinematics":
        if list(d.get("legs", [])) != list(LEGS):
            raise ValueError(f"kinematics.legs = {d.get('legs')!r}; this builder needs {list(LEGS)}")
        chains = {leg: [(np.asarray(k["pos"], float), np.asarray(k["quat"], float), int(k["joint"]),
                         np.asarray(k["joint_pos"], float), np.asarray(k["axis"], float))
                        for k in d["chains"][leg]] for leg in LEGS}
        joints = sorted(j for leg in LEGS for _, _, j, _, _ in chains[leg] if j >= 0)
        if joints != list(range(12)):
            raise ValueError(f"kinematics: the chains must use each joint 0..11 once, got {joints}")
        return cls(chains, {leg: np.asarray(d["foot"][leg], float) for leg in LEGS})
