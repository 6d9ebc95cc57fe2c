"""Procedural stand-ins for the YCB objects, built from primitives (deterministic, no data needed).

Each object is a tuple of :class:`Part` s in the real mesh's object frame (metres): designed at
roughly the real proportions and orientation (mug handle +x, mustard cap +z, drill lying flat with
chuck −x, banana along y curving to +x, ...), then scaled per axis and shifted so the union's
bounding box equals the catalogue ``bounds_m``. A part says how to decompose it for collision:
``"hull"`` (the part is convex), ``"pieces"`` (exact convex pieces given, e.g. sectors of a
revolved shell) or ``"coacd"`` (free-form; decomposed by coacd).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from dexbench.assets.objects.catalogue import ObjectInfo
from dexbench.errors import AssetError

GENERATOR_VERSION = 1
"""Bump when any shape below changes: it is part of the procedural cache key."""

_SECTIONS = 48


@dataclass(frozen=True)
class Part:
    """One watertight piece of a procedural object and how to decompose it for collision."""

    mesh: trimesh.Trimesh
    decomposition: str  # "hull" | "pieces" | "coacd"
    pieces: tuple[trimesh.Trimesh, ...] = ()


# --- primitives ---------------------------------------------------------------------------------


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def _box(size: Sequence[float], center: Sequence[float] = (0, 0, 0), yaw_deg: float = 0.0) -> Part:
    tf = trimesh.transformations.rotation_matrix(np.radians(yaw_deg), (0, 0, 1))
    tf[:3, 3] = center
    return Part(trimesh.creation.box(extents=size, transform=tf), "hull")


def _bar(p0: Sequence[float], p1: Sequence[float], width: float, thick: float) -> Part:
    """A box from ``p0`` to ``p1`` (in the xy plane), ``width`` across, ``thick`` in z."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    length = float(np.hypot(d[0], d[1]))
    yaw = np.degrees(np.arctan2(d[1], d[0]))
    c = (p0 + p1) / 2
    return _box((length, width, thick), (c[0], c[1], 0.0), yaw)


def _rounded_box(
    sx: float, sy: float, z0: float, z1: float, r: float, center: Sequence[float] = (0, 0)
) -> Part:
    """A vertical prism with rounded corners (hull of four corner cylinders)."""
    pts = []
    for cx in (center[0] - sx / 2 + r, center[0] + sx / 2 - r):
        for cy in (center[1] - sy / 2 + r, center[1] + sy / 2 - r):
            for a in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                for z in (z0, z1):
                    pts.append((cx + r * np.cos(a), cy + r * np.sin(a), z))
    return Part(_hull(np.array(pts)), "hull")


def _cylinder(r: float, p0: Sequence[float], p1: Sequence[float], sections: int = _SECTIONS) -> Part:
    seg = np.array([p0, p1], dtype=float)
    return Part(trimesh.creation.cylinder(radius=r, segment=seg, sections=sections), "hull")


def _solid_of_revolution(profile: Sequence[Sequence[float]], scale_xy=(1.0, 1.0)) -> Part:
    """A convex solid of revolution about z from a (radius, z) profile running axis to axis."""
    mesh = trimesh.creation.revolve(np.asarray(profile, float), sections=_SECTIONS)
    mesh.apply_scale((scale_xy[0], scale_xy[1], 1.0))
    return Part(mesh, "hull")


def _shell(
    outer: Sequence[Sequence[float]], wall: float, floor: float, sectors: int = 12, bands: int = 1
) -> Part:
    """An open-top revolved container about z with exact convex pieces (wall sectors + floor).

    ``outer`` is the outside (radius, z) profile from the bottom edge to the rim; the inside is
    ``wall`` thinner in radius and the floor ``floor`` thick (m). Pieces: the floor, then
    ``sectors`` × ``bands`` wall pieces (hulls of profile runs, so keep each run nearly straight).
    """
    outer = np.asarray(outer, float)
    inner = outer.copy()
    inner[:, 0] -= wall
    inner[0, 1] += floor
    z0 = outer[0, 1]
    profile = np.vstack([[0.0, z0], outer, inner[::-1], [0.0, inner[0, 1]]])
    mesh = trimesh.creation.revolve(profile, sections=_SECTIONS)

    def ring(rz: np.ndarray, angles: np.ndarray) -> np.ndarray:
        return np.array([(r * np.cos(a), r * np.sin(a), z) for r, z in rz for a in angles])

    pieces = []
    floor_angles = np.linspace(0, 2 * np.pi, _SECTIONS, endpoint=False)
    pieces.append(_hull(ring(np.array([outer[0], inner[0], [0, z0]]), floor_angles)))
    edges = np.linspace(0, 2 * np.pi, sectors + 1)
    for k in range(sectors):
        angles = np.linspace(edges[k], edges[k + 1], 3)
        cuts = np.linspace(0, len(outer) - 1, bands + 1).round().astype(int)
        for i, j in zip(cuts[:-1], cuts[1:], strict=True):
            band = np.vstack([outer[i : j + 1], inner[i : j + 1]])
            pieces.append(_hull(ring(band, angles)))
    return Part(mesh, "pieces", tuple(pieces))


def _tube(
    path: np.ndarray,
    radii: Sequence[float] | float,
    up: Sequence[float],
    decomposition: str = "pieces",
    n_pieces: int = 4,
    closed: bool = False,
    sections: int = 16,
) -> Part:
    """A tube of circular section swept along a planar ``path`` (n, 3) whose plane normal is ``up``.

    ``radii`` per path point (m). Exact convex pieces are hulls of consecutive runs of rings.
    """
    path = np.asarray(path, float)
    n = len(path)
    radii = np.broadcast_to(np.asarray(radii, float), (n,))
    up = np.asarray(up, float) / np.linalg.norm(up)
    tang = np.gradient(path, axis=0)
    if closed:
        tang = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    side = np.cross(tang, up)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    phi = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = path[:, None, :] + radii[:, None, None] * (
        np.cos(phi)[None, :, None] * side[:, None, :] + np.sin(phi)[None, :, None] * up
    )
    verts = rings.reshape(-1, 3)
    faces = []
    n_seg = n if closed else n - 1
    for i in range(n_seg):
        j = (i + 1) % n
        for s in range(sections):
            t = (s + 1) % sections
            a, b, c, d = i * sections + s, i * sections + t, j * sections + t, j * sections + s
            faces += [(a, b, c), (a, c, d)]
    if not closed:
        verts = np.vstack([verts, path[0], path[-1]])
        c0, c1 = len(verts) - 2, len(verts) - 1
        last = (n - 1) * sections
        for s in range(sections):
            t = (s + 1) % sections
            faces += [(c0, t, s), (c1, last + s, last + t)]
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    pieces = []
    if decomposition == "pieces":
        bounds = np.linspace(0, n_seg, n_pieces + 1).round().astype(int)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            idx = [k % n for k in range(a, b + 1)]
            pieces.append(_hull(rings[idx].reshape(-1, 3)))
    return Part(mesh, decomposition, tuple(pieces))


def _arc(center, radius_xy, a0: float, a1: float, n: int, plane: str = "xy") -> np.ndarray:
    """Points on an elliptical arc (angles in rad) in the ``xy`` / ``xz`` plane through center."""
    t = np.linspace(a0, a1, n)
    u, v = radius_xy[0] * np.cos(t), radius_xy[1] * np.sin(t)
    pts = np.zeros((n, 3)) + np.asarray(center, float)
    if plane == "xy":
        pts[:, 0] += u
        pts[:, 1] += v
    else:
        pts[:, 0] += u
        pts[:, 2] += v
    return pts


# --- objects (design units: metres, object frame) ----------------------------------------------


def _can(r: float, h: float) -> tuple[Part, ...]:
    return (_cylinder(r, (0, 0, -h / 2), (0, 0, h / 2)),)


def _mustard() -> tuple[Part, ...]:
    body = _solid_of_revolution(
        [
            (0, -0.080),
            (0.0485, -0.080),
            (0.0485, 0.030),
            (0.036, 0.058),
            (0.018, 0.072),
            (0, 0.072),
        ],
        scale_xy=(1.0, 0.69),
    )
    cap = _cylinder(0.016, (0, 0, 0.068), (0, 0, 0.098))
    nozzle = _solid_of_revolution([(0, 0.097), (0.010, 0.097), (0.003, 0.112), (0, 0.112)])
    return body, cap, nozzle


def _banana() -> tuple[Part, ...]:
    t = np.linspace(0, 1, 24)
    p0, p1, p2, p3 = (np.array(p) for p in ((-0.015, -0.095), (-0.022, 0.03), (0.0, 0.07), (0.06, 0.066)))
    xy = (
        ((1 - t) ** 3)[:, None] * p0
        + (3 * (1 - t) ** 2 * t)[:, None] * p1
        + (3 * (1 - t) * t**2)[:, None] * p2
        + (t**3)[:, None] * p3
    )
    path = np.column_stack([xy, np.zeros(len(t))])
    radii = 0.005 + 0.014 * np.sin(np.pi * np.clip(t * 1.1, 0, 1)) ** 0.6
    radii[-3:] = 0.006  # stem
    return (_tube(path, radii, up=(0, 0, 1), decomposition="coacd", sections=16),)


def _pitcher() -> tuple[Part, ...]:
    body = _shell(
        [(0.052, -0.137), (0.064, -0.090), (0.066, -0.030), (0.060, 0.040), (0.055, 0.106)],
        wall=0.004,
        floor=0.006,
        sectors=8,
        bands=2,
    )
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    s = np.linspace(-np.pi / 2, np.pi / 2, 14)
    # Handle loop on the +x+y side, in the vertical plane through the axis along d.
    radial = 0.060 + 0.030 * np.cos(s)
    z = 0.030 + 0.060 * np.sin(s)
    path = radial[:, None] * d + z[:, None] * np.array([0, 0, 1.0])
    up = np.cross(d, (0, 0, 1))
    handle = _tube(path, 0.007, up=up, n_pieces=4)
    return body, handle


def _bleach() -> tuple[Part, ...]:
    body = _rounded_box(0.103, 0.068, -0.105, 0.085, 0.02)
    sx, sy = 0.06, 0.045
    shoulder_pts = np.vstack(
        [
            body.mesh.vertices[body.mesh.vertices[:, 2] > 0.08],
            [(x * sx / 2 + 0.006, y * sy / 2, 0.118) for x in (-1, 1) for y in (-1, 1)],
        ]
    )
    shoulder = Part(_hull(shoulder_pts), "hull")
    cap = _cylinder(0.017, (0.006, 0, 0.115), (0.006, 0, 0.145))
    return body, shoulder, cap


def _bowl() -> tuple[Part, ...]:
    outer = [(0.035, -0.025), (0.055, -0.018), (0.070, -0.005), (0.078, 0.012), (0.081, 0.030)]
    return (_shell(outer, wall=0.004, floor=0.004, sectors=10, bands=2),)


def _mug() -> tuple[Part, ...]:
    body = _shell([(0.044, -0.037), (0.046, 0.045)], wall=0.004, floor=0.006, sectors=12)
    body = Part(
        body.mesh.copy().apply_translation((-0.004, 0, 0)),
        "pieces",
        tuple(p.copy().apply_translation((-0.004, 0, 0)) for p in body.pieces),
    )
    path = _arc((0.037, 0, 0.005), (0.026, 0.028), -np.pi / 2, np.pi / 2, 14, plane="xz")
    handle = _tube(path, 0.0055, up=(0, 1, 0), n_pieces=4)
    return body, handle


def _drill() -> tuple[Part, ...]:
    barrel = Part(
        trimesh.creation.cylinder(radius=1.0, segment=[(-0.075, 0, 0), (0.075, 0, 0)], sections=32)
        .apply_scale((1.0, 0.024, 0.029))
        .apply_translation((0.0, 0.060, 0.0)),
        "hull",
    )
    chuck = _solid_of_revolution([(0, 0), (0.016, 0), (0.012, 0.032), (0, 0.032)])
    tf = trimesh.transformations.rotation_matrix(-np.pi / 2, (0, 1, 0))
    tf[:3, 3] = (-0.074, 0.062, 0.0)
    chuck.mesh.apply_transform(tf)
    handle = Part(
        _hull(
            [
                (x, y, z)
                for x, y in ((-0.005, 0.045), (0.045, 0.045), (0.0, -0.070), (0.045, -0.070))
                for z in (-0.019, 0.019)
            ]
        ),
        "hull",
    )
    battery = _box((0.115, 0.036, 0.058), (0.008, -0.086, 0.0))
    return barrel, chuck, handle, battery


def _scissors() -> tuple[Part, ...]:
    blade_a = Part(
        _hull([(x, y, z) for x, y in ((0.012, 0.0), (0.036, 0.0), (0.040, 0.130)) for z in (-0.002, 0.002)]),
        "hull",
    )
    blade_b = Part(
        _hull(
            [(x, y, z) for x, y in ((0.018, -0.005), (0.040, 0.0), (0.036, 0.120)) for z in (0.001, 0.005)]
        ),
        "hull",
    )
    ring_l = _tube(
        _arc((-0.030, -0.040, 0), (0.021, 0.027), 0, 2 * np.pi, 24)[:-1],
        0.007,
        up=(0, 0, 1),
        decomposition="coacd",
        closed=True,
    )
    ring_r = _tube(
        _arc((0.022, -0.040, 0), (0.014, 0.026), 0, 2 * np.pi, 24)[:-1],
        0.007,
        up=(0, 0, 1),
        decomposition="coacd",
        closed=True,
    )
    return blade_a, blade_b, ring_l, ring_r


def _marker() -> tuple[Part, ...]:
    body = _cylinder(0.0102, (0, -0.057, 0), (0, 0.050, 0))
    cap = _cylinder(0.0095, (0, 0.050, 0), (0, 0.064, 0))
    return body, cap


def _large_clamp() -> tuple[Part, ...]:
    t = 0.040
    return (
        _bar((-0.068, 0.072), (0.004, 0.000), 0.016, t),  # upper-left jaw
        _bar((0.040, 0.090), (0.035, 0.000), 0.020, t),  # upper-right jaw
        _box((0.085, 0.016, t), (0.008, -0.004, 0)),  # pivot bridge
        _bar((-0.030, -0.010), (-0.020, -0.075), 0.016, t),  # left handle
        _bar((0.046, -0.010), (0.030, -0.075), 0.016, t),  # right handle
        _box((0.060, 0.012, t), (0.005, -0.075, 0)),  # handle bottom
    )


def _extra_large_clamp() -> tuple[Part, ...]:
    t = 0.036
    return (
        _bar((-0.030, 0.010), (0.080, 0.090), 0.018, t),  # upper jaw
        _bar((-0.095, -0.010), (0.105, -0.068), 0.020, t),  # lower jaw / handle
        _rounded_box(0.080, 0.060, -t / 2, t / 2, 0.012, center=(-0.060, 0.010)),  # body
    )


_DESIGNS: dict[str, Callable[[], tuple[Part, ...]]] = {
    "002_master_chef_can": lambda: _can(0.051, 0.141),
    "003_cracker_box": lambda: (_box((0.072, 0.164, 0.213)),),
    "004_sugar_box": lambda: (_box((0.048, 0.093, 0.176)),),
    "005_tomato_soup_can": lambda: _can(0.034, 0.101),
    "006_mustard_bottle": _mustard,
    "007_tuna_fish_can": lambda: _can(0.043, 0.034),
    "008_pudding_box": lambda: (_box((0.113, 0.090, 0.039), yaw_deg=152.4),),
    "009_gelatin_box": lambda: (_box((0.089, 0.073, 0.030), yaw_deg=76.9),),
    "010_potted_meat_can": lambda: (_rounded_box(0.102, 0.057, -0.044, 0.039, 0.012),),
    "011_banana": _banana,
    "019_pitcher_base": _pitcher,
    "021_bleach_cleanser": _bleach,
    "024_bowl": _bowl,
    "025_mug": _mug,
    "035_power_drill": _drill,
    "036_wood_block": lambda: (_box((0.091, 0.090, 0.206), yaw_deg=-167.8),),
    "037_scissors": _scissors,
    "040_large_marker": _marker,
    "051_large_clamp": _large_clamp,
    "052_extra_large_clamp": _extra_large_clamp,
    "061_foam_brick": lambda: (_box((0.052, 0.078, 0.051)),),
}


def _fit(parts: tuple[Part, ...], bounds: tuple) -> tuple[Part, ...]:
    """Scale per axis and shift ``parts`` so their joint bounding box equals ``bounds`` (m)."""
    lo = np.min([p.mesh.bounds[0] for p in parts], axis=0)
    hi = np.max([p.mesh.bounds[1] for p in parts], axis=0)
    t_lo, t_hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    scale = (t_hi - t_lo) / (hi - lo)
    if np.any(np.abs(scale - 1) > 0.35):
        raise AssetError(f"procedural design is far from its bounds (scale {scale}): fix the design")
    tf = np.diag([*scale, 1.0])
    tf[:3, 3] = t_lo - lo * scale

    def move(m: trimesh.Trimesh) -> trimesh.Trimesh:
        return m.copy().apply_transform(tf)

    return tuple(Part(move(p.mesh), p.decomposition, tuple(move(q) for q in p.pieces)) for p in parts)


def object_parts(info: ObjectInfo) -> tuple[Part, ...]:
    """The procedural parts of ``info`` in its object frame (m), fitted to ``info.bounds_m``."""
    design = _DESIGNS.get(info.ycb_name)
    if design is None:
        raise AssetError(f"no procedural design for {info.ycb_name!r}: add one to procedural.py")
    return _fit(design(), info.bounds_m)


def procedural_mesh(info: ObjectInfo) -> trimesh.Trimesh:
    """All parts of ``info`` concatenated into one mesh (object frame, m)."""
    return trimesh.util.concatenate([p.mesh for p in object_parts(info)])
