"""The DexYCB object catalogue: names, published sizes and masses, and measured mesh bounds.

Published dimensions and masses are from the YCB object set paper (Calli et al. 2015, "The YCB
object and model set"). ``bounds_m`` are the axis-aligned bounds of the real YCB ``textured.obj``
meshes in their own object frame (metres), measured once; procedural meshes use the same frame.

``symmetric`` (ADD-S in the Track metrics, `dexbench.metrics.track`) marks the solids of revolution,
whose spin about their axis no shape measure can see. Decided per object from its shape and
checked on the YCB scans (3000 surface samples, rotations of 30°, 60°, 90° and 180° about each
object axis: a symmetric object's closest-point distance ADD-S stays at the sampling floor, 0.8–2.3
mm, at every angle while its ADD grows to 4–12 cm): ``002_master_chef_can``,
``005_tomato_soup_can``, ``007_tuna_fish_can`` and ``024_bowl`` (about their z axis) and
``040_large_marker`` (about its long y axis). Not symmetric: ``010_potted_meat_can`` (a rounded
box: 5–11 mm at 30–90°), ``025_mug`` and ``019_pitcher_base`` (handles), ``006_mustard_bottle``
(5–10 mm about z). Objects symmetric only under discrete flips (the boxes, the clamps, the wood
block and foam brick at 180°, which PoseCNN also scores with ADD-S) keep ADD (*choice*: a box
turned over is a motion the reference did not make, even if its shape hides it; only a continuous
symmetry makes part of the pose unobservable at every angle).
"""


from __future__ import annotations

from dataclasses import dataclass

from dexbench.errors import AssetError

Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class ObjectInfo:
    """One catalogue object.

    ``extents_m``: published outer dimensions (m, in the order the YCB paper lists them, not tied to
    object axes). ``mass_kg``: published mass (kg). ``bounds_m``: ((xmin, ymin, zmin),
    (xmax, ymax, zmax)) of the real mesh in the object frame (m). ``id``: ``ycb/<ycb_name>``.
    ``dexycb_index``: DexYCB's 1-based object index. ``symmetric``: a solid of revolution, scored
    with ADD-S (module docstring).
    """

    ycb_name: str
    short: str
    id: str
    extents_m: tuple[float, ...]
    mass_kg: float
    bounds_m: Bounds
    dexycb_index: int
    symmetric: bool = False

    @property
    def size_m(self) -> tuple[float, float, float]:
        """Bounding-box size (x, y, z) of the object-frame bounds (m)."""
        lo, hi = self.bounds_m
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])


def _o(ycb: str, short: str, idx: int, ext: tuple[float, ...], mass: float, b: Bounds,
       symmetric: bool = False) -> ObjectInfo:
    return ObjectInfo(ycb, short, f"ycb/{ycb}", ext, mass, b, idx, symmetric)


OBJECTS: tuple[ObjectInfo, ...] = (
    _o(
        "002_master_chef_can",
        "master_chef_can",
        1,
        (0.102, 0.139),
        0.414,
        ((-0.051, -0.051, -0.071), (0.051, 0.051, 0.070)),
        symmetric=True,
    ),
    _o(
        "003_cracker_box",
        "cracker_box",
        2,
        (0.060, 0.158, 0.210),
        0.411,
        ((-0.034, -0.082, -0.107), (0.038, 0.082, 0.106)),
    ),
    _o(
        "004_sugar_box",
        "sugar_box",
        3,
        (0.038, 0.089, 0.175),
        0.514,
        ((-0.024, -0.047, -0.088), (0.025, 0.047, 0.088)),
    ),
    _o(
        "005_tomato_soup_can",
        "tomato_soup_can",
        4,
        (0.066, 0.101),
        0.349,
        ((-0.034, -0.034, -0.052), (0.034, 0.034, 0.049)),
        symmetric=True,
    ),
    _o(
        "006_mustard_bottle",
        "mustard",
        5,
        (0.050, 0.085, 0.175),
        0.603,
        ((-0.049, -0.034, -0.080), (0.048, 0.033, 0.112)),
    ),
    _o(
        "007_tuna_fish_can",
        "tuna_fish_can",
        6,
        (0.085, 0.033),
        0.171,
        ((-0.043, -0.043, -0.017), (0.043, 0.043, 0.017)),
        symmetric=True,
    ),
    _o(
        "008_pudding_box",
        "pudding_box",
        7,
        (0.035, 0.110, 0.089),
        0.187,
        ((-0.069, -0.064, -0.019), (0.068, 0.065, 0.020)),
    ),
    _o(
        "009_gelatin_box",
        "gelatin_box",
        8,
        (0.028, 0.085, 0.073),
        0.097,
        ((-0.045, -0.051, -0.014), (0.045, 0.050, 0.016)),
    ),
    _o(
        "010_potted_meat_can",
        "potted_meat_can",
        9,
        (0.050, 0.097, 0.082),
        0.370,
        ((-0.051, -0.030, -0.044), (0.051, 0.030, 0.039)),
    ),
    _o(
        "011_banana",
        "banana",
        10,
        (0.036, 0.190),
        0.066,
        ((-0.036, -0.101, -0.017), (0.073, 0.077, 0.020)),
    ),
    _o(
        "019_pitcher_base",
        "pitcher_base",
        11,
        (0.108, 0.235),
        0.178,
        ((-0.074, -0.072, -0.137), (0.076, 0.073, 0.106)),
    ),
    _o(
        "021_bleach_cleanser",
        "bleach_cleanser",
        12,
        (0.250, 0.098, 0.065),
        1.131,
        ((-0.056, -0.034, -0.105), (0.047, 0.034, 0.145)),
    ),
    _o(
        "024_bowl",
        "bowl",
        13,
        (0.159, 0.053),
        0.147,
        ((-0.081, -0.080, -0.025), (0.081, 0.081, 0.030)),
        symmetric=True,
    ),
    _o(
        "025_mug",
        "mug",
        14,
        (0.080, 0.082),
        0.118,
        ((-0.050, -0.046, -0.037), (0.067, 0.047, 0.045)),
    ),
    _o(
        "035_power_drill",
        "power_drill",
        15,
        (0.035, 0.046, 0.184),
        0.895,
        ((-0.106, -0.104, -0.027), (0.078, 0.084, 0.031)),
    ),
    _o(
        "036_wood_block",
        "wood_block",
        16,
        (0.085, 0.085, 0.200),
        0.729,
        ((-0.052, -0.051, -0.103), (0.052, 0.052, 0.103)),
    ),
    _o(
        "037_scissors",
        "scissors",
        17,
        (0.087, 0.200, 0.014),
        0.082,
        ((-0.055, -0.071, -0.008), (0.041, 0.130, 0.008)),
    ),
    _o(
        "040_large_marker",
        "large_marker",
        18,
        (0.018, 0.121),
        0.0158,
        ((-0.010, -0.057, -0.009), (0.011, 0.064, 0.010)),
        symmetric=True,
    ),
    _o(
        "051_large_clamp",
        "large_clamp",
        19,
        (0.125, 0.165, 0.032),
        0.125,
        ((-0.070, -0.081, -0.019), (0.050, 0.090, 0.021)),
    ),
    _o(
        "052_extra_large_clamp",
        "extra_large_clamp",
        20,
        (0.165, 0.213, 0.037),
        0.202,
        ((-0.101, -0.072, -0.018), (0.109, 0.093, 0.018)),
    ),
    _o(
        "061_foam_brick",
        "foam_brick",
        21,
        (0.050, 0.075, 0.050),
        0.028,
        ((-0.026, -0.039, -0.026), (0.027, 0.039, 0.025)),
    ),
)

_BY_NAME: dict[str, ObjectInfo] = {}
for _info in OBJECTS:
    for _key in (_info.short, _info.ycb_name, _info.id):
        _BY_NAME[_key] = _info


def short_names() -> tuple[str, ...]:
    """Short names of all catalogue objects, in catalogue order."""
    return tuple(o.short for o in OBJECTS)


def lookup(name: str) -> ObjectInfo:
    """The object named by short name (``mustard``), YCB name or canonical id (``ycb/...``)."""
    info = _BY_NAME.get(name)
    if info is None:
        raise AssetError(
            f"unknown object {name!r}: use a short name ({', '.join(short_names())}), "
            "a YCB name like '006_mustard_bottle' or an id like 'ycb/006_mustard_bottle'"
        )
    return info


def by_dexycb_index(index: int) -> ObjectInfo:
    """The object with DexYCB's 1-based object index (1 = 002_master_chef_can … 21 = 061_foam_brick)."""
    for info in OBJECTS:
        if info.dexycb_index == index and not isinstance(index, bool):
            return info
    raise AssetError(
        f"unknown DexYCB object index {index!r}: DexYCB indices run 1..{len(OBJECTS)} "
        "(see meta.yml ycb_ids and the catalogue)"
    )
