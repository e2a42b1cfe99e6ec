"""Host side of the closed-form terrain contacts (``SimConfig.terrain_contacts = "probes"``).

:class:`TerrainContacts` builds the probe table of ``kernels/terrain_contacts.py`` from the
model's shapes, and after Newton's ``CollisionPipeline.collide`` appends the robot-terrain and
box-terrain contacts to the same :class:`newton.Contacts` buffer (two launches a physics step, no
host synchronisation, capturable). The terrain pairs are left out of Newton's pair list
(:func:`corridorpush.scene.contact_pairs`), so every other pair (robot-box, obstacles) is still
Newton's.

Probes per shape (unit coordinates, scaled in the kernel by the shape's current scale, so each
world's box size is its own):

=========  ===========================================  ======
shape      points                                       radius
=========  ===========================================  ======
sphere     centre                                       radius
capsule    the two ends of its segment                  radius
box        8 corners, 6 face centres                    0
cylinder   8 points on each rim                         0
=========  ===========================================  ======

A robot has 5 spheres (feet, head), 8 calf capsules, 5 boxes (trunk, thighs) and 5 cylinders
(hips, head): 171 probes, plus 14 for the box and the grid vertices under its footprint. A
probe above the patch's highest point returns at once; only probes within their radius plus
the contact gap of a triangle write a contact (about 4 a standing robot, 5-9 a box resting
flat).
"""

from __future__ import annotations

import itertools

import numpy as np
import warp as wp

import newton
from .kernels import terrain_contacts as _k

from .config import TERRAIN_COLLIDERS, SimConfig

_CYLINDER_RIM = 8


def _unit_probes(geo: int) -> list[tuple[float, float, float]]:
    if geo == int(newton.GeoType.SPHERE):
        return [(0.0, 0.0, 0.0)]
    if geo == int(newton.GeoType.CAPSULE):
        return [(0.0, 0.0, -1.0), (0.0, 0.0, 1.0)]
    if geo == int(newton.GeoType.BOX):
        corners = list(itertools.product((-1.0, 1.0), repeat=3))
        faces = [tuple(s * (i == j) for j in range(3)) for i in range(3) for s in (-1.0, 1.0)]
        return [tuple(float(x) for x in p) for p in corners + faces]
    if geo == int(newton.GeoType.CYLINDER):
        t = 2.0 * np.pi * np.arange(_CYLINDER_RIM) / _CYLINDER_RIM
        return [(float(np.cos(a)), float(np.sin(a)), z) for z in (-1.0, 1.0) for a in t]
    raise ValueError(f"terrain probes: shape type {newton.GeoType(geo).name} is not supported "
                     "(sphere, capsule, box, cylinder)")


def probe_table(model: newton.Model, robot_shape_range: np.ndarray, box_shape: np.ndarray,
                terrain_colliders: str) -> tuple[np.ndarray, np.ndarray]:
    """(P,) int32 shape offsets in a world's robot shapes (-1: the box) and (P, 3) float32 unit
    coordinates of every probe, for the robot shapes ``terrain_colliders`` keeps against the
    ground and the box. World 0's shapes stand for all worlds (every world holds the same
    robot)."""
    types = model.shape_type.numpy()
    names = [lbl.split("/")[-1] for lbl in model.shape_label]
    keep = TERRAIN_COLLIDERS[terrain_colliders]
    lo, hi = (int(x) for x in robot_shape_range[0])
    shapes, units = [], []
    for s in range(lo, hi):
        if keep is not None and not any(names[s] == k or names[s].endswith("_" + k)
                                        for k in keep):
            continue
        for u in _unit_probes(int(types[s])):
            shapes.append(s - lo)
            units.append(u)
    for u in _unit_probes(int(types[int(box_shape[0])])):
        shapes.append(-1)
        units.append(u)
    return np.asarray(shapes, np.int32), np.asarray(units, np.float32)


def contacts_per_env(num_probes: int, window: int) -> int:
    """Most terrain contacts one world can write: one a probe, one a grid vertex."""
    return num_probes + window * window


def vertex_window(max_box_edge: float, cell: float) -> int:
    """Grid vertices along one side of the window under a cube of edge ``max_box_edge`` [m]
    turned any way: its footprint spans at most its space diagonal, sqrt(3) edges, which holds
    at most floor(diagonal / cell) + 1 vertices of a ``cell`` [m] grid."""
    return int(np.floor(np.sqrt(3.0) * max_box_edge / cell)) + 1


class TerrainContacts:
    """Closed-form robot/box-terrain contacts appended to one Newton ``Contacts`` buffer (see
    module). Built by :meth:`for_scene`."""

    def __init__(self, sc, cfg: SimConfig, heights: wp.array, env_variant: wp.array,
                 contacts: newton.Contacts):
        model, dev = sc.model, sc.model.device
        shapes, units = probe_table(model, sc.robot_shape_range, sc.box_shape,
                                    cfg.terrain_colliders)
        self.num_probes = len(shapes)
        self.window = vertex_window(float(cfg.rand.box_size[1]), cfg.terrain.resolution)
        self.per_env = contacts_per_env(self.num_probes, self.window)
        self._n = len(sc.robot_shape_range)
        self._device = dev
        self._probe_shape = wp.array(shapes, dtype=wp.int32, device=dev)
        self._probe_u = wp.array(units, dtype=wp.vec3, device=dev)
        self._robot_start = wp.array(sc.robot_shape_range[:, 0].astype(np.int32),
                                     dtype=wp.int32, device=dev)
        top = sc.terrain.heights.reshape(sc.terrain.heights.shape[0], -1).max(axis=1)
        scene = _k.TerrainScene()
        scene.box_shape = wp.array(sc.box_shape.astype(np.int32), dtype=wp.int32, device=dev)
        scene.terrain_shape = wp.array(sc.ground_shape.astype(np.int32), dtype=wp.int32,
                                       device=dev)
        scene.env_variant = env_variant
        scene.heights = heights
        scene.variant_top = wp.array(top, dtype=wp.float32, device=dev)
        scene.half = float(sc.terrain.half_size)
        for f in ("shape_type", "shape_scale", "shape_transform", "shape_body", "shape_margin",
                  "shape_gap"):
            setattr(scene, f, getattr(model, f))
        self._scene = scene
        out = _k.ContactsOut()
        out.contact_max = contacts.rigid_contact_max
        out.count = contacts.rigid_contact_count
        for f in ("shape0", "shape1", "point0", "point1", "offset0", "offset1", "normal",
                  "margin0", "margin1", "tids"):
            setattr(out, f, getattr(contacts, "rigid_contact_" + f))
        self._out = out

    @classmethod
    def for_scene(cls, cfg: SimConfig, sc, heights: wp.array, env_variant: wp.array,
                  contacts: newton.Contacts) -> "TerrainContacts | None":
        """The probes of a built scene (``corridorpush.scene.Scene``) writing into
        ``contacts`` if ``cfg`` turns them on (:func:`corridorpush.scene.uses_terrain_probes`),
        else None. ``heights`` (V, n, n) [m] and ``env_variant`` (N,) are the terrain pool on
        the device."""
        from .scene import uses_terrain_probes

        if not uses_terrain_probes(cfg, sc):
            return None
        return cls(sc, cfg, heights, env_variant, contacts)

    def append(self, state: newton.State) -> None:
        """Write this state's terrain contacts after the ones already in the buffer."""
        wp.launch(_k.probe_terrain, dim=(self._n, self.num_probes),
                  inputs=[self._probe_shape, self._probe_u, self._robot_start, self._scene,
                          state.body_q],
                  outputs=[self._out], device=self._device)
        wp.launch(_k.box_terrain_vertices, dim=(self._n, self.window * self.window),
                  inputs=[self.window, self._scene, state.body_q], outputs=[self._out],
                  device=self._device)
