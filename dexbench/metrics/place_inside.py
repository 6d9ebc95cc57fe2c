"""PlaceInside family metrics (SPEC §4 PlaceInside): object centre inside the container, resting.

World frame metres, quaternions wxyz. The container's inner volume is modelled (*choice*: ViViDex
reports place-inside success but not its criterion, PAPERS.md A3) as an upright cylinder fixed in the
container's frame: axis parallel to the container's local +z through ``center_local`` (x, y), radius
``radius``, between the local heights ``floor_z_local`` and ``rim_z_local``. `container_from_mesh`
derives one from the container mesh's bounding box.

Success: at the final frame the object centre is inside that volume and the object is resting (world
speed < 0.05 m/s, *choice*), and the episode did not end early.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexbench.geometry import quat_to_mat

REST_SPEED = 0.05  # m/s, *choice*: final object speed below which it counts as resting
INNER_RADIUS_FRACTION = 0.9  # *choice*: inner radius / bounding-box half-width (wall thickness)


@dataclass(frozen=True)
class Container:
    """An upright cylindrical inner volume in the container frame (m). ``center_local`` (3,) sets the
    axis (its x, y; its z is informational, the mid-height in `container_from_mesh`)."""

    center_local: np.ndarray
    radius: float
    floor_z_local: float
    rim_z_local: float


def container_from_mesh(vertices: np.ndarray, radius_fraction: float = INNER_RADIUS_FRACTION) -> Container:
    """Cylinder from container-frame mesh vertices (V, 3), container upright along local +z.

    Axis through the bounding-box centre (x, y); radius = ``radius_fraction`` · the smaller horizontal
    half-width (*choice*: 0.9, allowing for the wall); floor / rim = the box's bottom / top.
    """
    v = np.asarray(vertices, dtype=float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    half_width = float(min(hi[0] - lo[0], hi[1] - lo[1])) / 2.0
    return Container(
        center_local=(lo + hi) / 2.0,
        radius=radius_fraction * half_width,
        floor_z_local=float(lo[2]),
        rim_z_local=float(hi[2]),
    )


def inside(
    point_world: np.ndarray, container_pos: np.ndarray, container_quat: np.ndarray, container: Container
) -> bool:
    """Whether a world point (3,) lies in the container's volume (boundary included), for the
    container frame at ``container_pos`` (3,) / ``container_quat`` (4,)."""
    rot = quat_to_mat(container_quat)
    local = rot.T @ (np.asarray(point_world, dtype=float) - np.asarray(container_pos, dtype=float))
    radial = float(np.linalg.norm(local[:2] - np.asarray(container.center_local, dtype=float)[:2]))
    return bool(radial <= container.radius and container.floor_z_local <= local[2] <= container.rim_z_local)


def place_inside_metrics(
    object_pos: np.ndarray,
    container_pos: np.ndarray,
    container_quat: np.ndarray,
    container: Container,
    object_vel: np.ndarray | None = None,
    dt: float | None = None,
    failed: bool = False,
    rest_speed: float = REST_SPEED,
) -> dict[str, float]:
    """``place_success``, ``inside_final`` (1/0) and ``final_speed`` (m/s) over N frames.

    ``object_pos`` (N, 3) object centre; ``container_pos`` (N, 3), ``container_quat`` (N, 4).
    Speed: ‖object_vel[-1, :3]‖ when ``object_vel`` (N, 3) or (N, 6) (linear part first, as in a
    MuJoCo free joint's qvel) is given, else ‖x[-1] − x[-2]‖ / ``dt`` (world frame). Without either
    (or with one frame) the speed is NaN and the object does not count as resting.
    """
    pos = np.asarray(object_pos, dtype=float).reshape(-1, 3)
    cpos = np.asarray(container_pos, dtype=float).reshape(-1, 3)
    cquat = np.asarray(container_quat, dtype=float).reshape(-1, 4)
    in_final = inside(pos[-1], cpos[-1], cquat[-1], container)
    if object_vel is not None:
        vel = np.asarray(object_vel, dtype=float)
        speed = float(np.linalg.norm(vel.reshape(len(vel), -1)[-1, :3]))
    elif dt is not None and len(pos) >= 2:
        speed = float(np.linalg.norm(pos[-1] - pos[-2])) / dt
    else:
        speed = float("nan")
    ok = not failed and in_final and speed < rest_speed
    return {"place_success": float(ok), "inside_final": float(in_final), "final_speed": speed}
