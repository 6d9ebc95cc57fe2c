"""PlaceInside (ViViDex): put the object into a container (the YCB bowl) standing beside it.

The scene adds the bowl (``024_bowl``) as a second, free object at ``CONTAINER_OFFSET`` from the
object's start. The reference keeps the demonstration up to its lift, then carries the object over
the bowl and lowers it in, then holds. Success (SPEC §4): at the end the object's centre is inside
the container volume — an upright cylinder fitted to the bowl mesh (radius 0.9 × half-width, floor
to rim + ``RIM_MARGIN``, *choice*: a tall object standing in the bowl counts) — and the object is
resting (< 5 cm/s). Horizon: at least 80 manipulation steps. ``info["inside"]`` every step;
``info["is_success"]``: the success test on the latest frame (inside, resting by the last two
frames' finite difference, no failure so far).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from dexbench.metrics.place_inside import (
    INNER_RADIUS_FRACTION,
    REST_SPEED,
    Container,
    container_from_mesh,
    inside,
    place_inside_metrics,
)
from dexbench.references.segments import append_object_motion, lift_frame, moves
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks

CONTAINER = "bowl"
CONTAINER_OFFSET = (0.22, 0.05)  # m, bowl xy relative to the object's start, *choice*
RIM_MARGIN = 0.05  # m above the rim still counted as inside, *choice*
CARRY_HEIGHT = 0.12  # m of clearance above the bowl's rim during the carry
CARRY, LOWER, HOLD = 40, 25, 15  # frames
HORIZON = 80  # manipulation steps (ViViDex)


@functools.lru_cache(maxsize=4)
def container_volume(visual_mesh: str) -> Container:
    """The container's inner volume, from its visual mesh file (object frame, m)."""
    import trimesh

    mesh = trimesh.load(visual_mesh, force="mesh")
    c = container_from_mesh(np.asarray(mesh.vertices))
    return replace(c, rim_z_local=c.rim_z_local + RIM_MARGIN)


def place_inside_reference(base, objects, hand):
    from dexbench.assets.objects import load_object

    bowl = load_object(CONTAINER, mesh=objects[0].mesh_kind)  # the bowl's mesh kind is the task's
    cut = lift_frame(base)
    start = base.object_pos[0, 0]
    bowl_pos = np.array([start[0] + CONTAINER_OFFSET[0], start[1] + CONTAINER_OFFSET[1],
                         bowl.rest_height])
    rim = bowl_pos[2] + bowl.info.bounds_m[1][2]
    q = base.object_quat[cut, 0]
    above = np.array([bowl_pos[0], bowl_pos[1], rim + CARRY_HEIGHT])
    floor = bowl_pos[2] + container_volume(str(bowl.visual_mesh)).floor_z_local
    placed = np.array([bowl_pos[0], bowl_pos[1], floor + 0.005 + objects[0].rest_height])
    pos, quat = moves(base.object_pos[cut, 0], q,
                      [(above, q, CARRY), (placed, q, LOWER), (placed, q, HOLD)])
    ref = append_object_motion(_first_object(base), cut, pos, quat,
                               "place inside: carry and lower into the bowl")
    T = ref.T
    ref = replace(
        ref,
        object_ids=(*ref.object_ids, bowl.id),
        object_pos=np.concatenate([ref.object_pos, np.tile(bowl_pos, (T, 1, 1))], axis=1),
        object_quat=np.concatenate([ref.object_quat, np.tile([1.0, 0, 0, 0], (T, 1, 1))], axis=1),
    ).validate("place_inside")
    return ref, (objects[0], bowl)


def _first_object(ref):
    return replace(ref.copy(), object_ids=ref.object_ids[:1], object_pos=ref.object_pos[:, :1],
                   object_quat=ref.object_quat[:, :1], contacts=None)


def place_inside_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    return place_inside_metrics(rec.object_pos[:, 0], rec.object_pos[:, 1], rec.object_quat[:, 1],
                                container_volume(rec.object_meshes[1]), dt=rec.dt,
                                failed=rec.failed)


@dataclass(frozen=True)
class PlaceInsideConfig:
    """The constants that define a PlaceInside task (hashed into its fingerprint)."""

    container: str = CONTAINER
    container_offset_m: tuple[float, float] = CONTAINER_OFFSET
    rim_margin_m: float = RIM_MARGIN
    carry_height_m: float = CARRY_HEIGHT
    frames: tuple[int, int, int] = (CARRY, LOWER, HOLD)
    horizon: int = HORIZON
    rest_speed_m_s: float = REST_SPEED
    inner_radius_fraction: float = INNER_RADIUS_FRACTION


class PlaceInsideHooks(FamilyHooks):
    """``info["inside"]``: the object's centre is inside the container volume now."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.bowl = container_volume(str(env.task.objects[1].visual_mesh))

    def step_info(self, state) -> dict:
        pos, quat = state.objects_pos, state.objects_quat
        return {"inside": inside(pos[0], pos[1], quat[1], self.bowl)}


PLACE_INSIDE = Family(
    name="PlaceInside",
    goal_text="carry the object over the bowl beside it and put it inside",
    success_text="object centre inside the bowl's volume and resting (< 5 cm/s) at the end",
    default_reward="position",
    metrics=place_inside_episode_metrics,
    success_key="place_success",
    min_manipulation_steps=HORIZON,
    make_reference=place_inside_reference,
    hooks=PlaceInsideHooks,
    config=PlaceInsideConfig(),
)
