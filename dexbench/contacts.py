"""Per-step hand–object contacts: where, which way, how hard, and which finger.

One vectorised pass over MuJoCo's active contacts (no name lookups): for every contact between a
hand geom (a link group ≥ 0 of `dexbench.assets.hands.spec.LINK_GROUPS`) and an object geom,

- ``pos`` (n, 3): contact point, world frame, m;
- ``normal`` (n, 3): unit normal pointing INTO the object (world);
- ``normal_force`` (n,): normal force on the object, N (≥ 0);
- ``friction_force`` (n, 3): tangential force on the object, world, N;
- ``link`` (n,): link group (0 palm, 1 thumb, 2 index, …); ``obj`` (n,): object index.

Forces come from the constraint solver: with elliptic friction cones (DexBench's default) the
contact-frame force is ``efc_force[efc_address : efc_address + dim]`` (normal, then tangential);
with pyramidal cones `mujoco.mj_contactForce` converts it. MuJoCo's contact normal points from
geom1 to geom2 and the force acts on geom2, so both flip when the object is geom1.

`hand_object_penetration` gives the deepest hand–object penetration of the current state (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

N_LINKS = 6


@dataclass(slots=True)
class Contacts:
    """Hand–object contacts of one step (see the module docstring for units and frames)."""

    pos: np.ndarray
    normal: np.ndarray
    normal_force: np.ndarray
    friction_force: np.ndarray
    link: np.ndarray
    obj: np.ndarray

    def __len__(self) -> int:
        return len(self.link)

    def on(self, obj: int) -> Contacts:
        """The contacts on one object."""
        sel = self.obj == obj
        return Contacts(self.pos[sel], self.normal[sel], self.normal_force[sel],
                        self.friction_force[sel], self.link[sel], self.obj[sel])


def empty() -> Contacts:
    z3 = np.zeros((0, 3))
    return Contacts(z3, z3.copy(), np.zeros(0), z3.copy(), np.zeros(0, int), np.zeros(0, int))


def hand_object_contacts(model: mujoco.MjModel, data: mujoco.MjData, geom_link: np.ndarray,
                         geom_object: np.ndarray) -> Contacts:
    """The hand–object contacts of the current state (``geom_link`` / ``geom_object``: per-geom
    link group and object index, −1 for neither, as in `SceneIndex`)."""
    n = data.ncon
    if not n:
        return empty()
    con = data.contact
    geom = con.geom[:n]
    link, obj = geom_link[geom], geom_object[geom]  # (n, 2)
    obj2 = (link[:, 0] >= 0) & (obj[:, 1] >= 0)  # hand is geom1, object geom2
    obj1 = (link[:, 1] >= 0) & (obj[:, 0] >= 0)  # object is geom1
    rows = np.nonzero(obj2 | obj1)[0]
    if not rows.size:
        return empty()
    frame = con.frame[rows].reshape(-1, 3, 3)
    if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        adr = con.efc_address[rows]
        dim = con.dim[rows]
        f = np.zeros((len(rows), 3))
        valid = adr >= 0
        f[valid, 0] = data.efc_force[adr[valid]]
        tang = valid & (dim >= 3)
        f[tang, 1] = data.efc_force[adr[tang] + 1]
        f[tang, 2] = data.efc_force[adr[tang] + 2]
    else:
        f = np.zeros((len(rows), 3))
        f6 = np.zeros(6)
        for i, r in enumerate(rows):
            mujoco.mj_contactForce(model, data, int(r), f6)
            f[i] = f6[:3]
    sign = np.where(obj2[rows], 1.0, -1.0)
    world = np.einsum("nij,ni->nj", frame, f) * sign[:, None]  # force on the object, world
    normal = frame[:, 0] * sign[:, None]
    normal_force = np.maximum(f[:, 0], 0.0)
    friction = world - normal_force[:, None] * normal
    return Contacts(
        pos=con.pos[rows].copy(), normal=normal, normal_force=normal_force,
        friction_force=friction, link=np.where(obj2[rows], link[rows, 0], link[rows, 1]),
        obj=np.where(obj2[rows], obj[rows, 1], obj[rows, 0]),
    )


def hand_object_penetration(data: mujoco.MjData, geom_link: np.ndarray, geom_object: np.ndarray,
                            obj: int = 0) -> float:
    """Deepest hand–object penetration now (m, ≥ 0): −min MuJoCo contact ``dist`` over the contacts
    between a hand geom (link group ≥ 0) and a geom of object ``obj``; 0 without penetration (a
    contact inside its margin has ``dist`` > 0 and does not count)."""
    n = data.ncon
    if not n:
        return 0.0
    geom = data.contact.geom[:n]
    link, on = geom_link[geom], geom_object[geom] == obj  # (n, 2)
    pair = ((link[:, 0] >= 0) & on[:, 1]) | ((link[:, 1] >= 0) & on[:, 0])
    if not pair.any():
        return 0.0
    return max(0.0, -float(data.contact.dist[:n][pair].min()))
