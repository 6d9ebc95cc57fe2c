"""TCDM object MJCFs: their joint layout, and articulated objects (TCDM's door) as scene assets.

**Joint layout** (`mjcf_joints`). TCDM's ``s_0`` states are MuJoCo ``qpos`` of its scene: the 30
Adroit joints, then the object's own joints in the model's order. MuJoCo orders joints body by
body (depth first, in document order), each body's joints in document order; a ``slide`` or
``hinge`` joint holds 1 qpos value, a ``ball`` 4, a ``free`` (``<freejoint>``) 7. An unspecified
type is MuJoCo's default ``hinge``: the ``class`` defaults of TCDM's ``common.xml`` (not in the
shared data) set no joint type in the object files (their slides say ``type="slide"``).

**Free or articulated** (`JointLayout.articulated`). TCDM tracks the body named ``object``
(``envs/suite/tcdm.py``: ``<model>/object``). When that body carries TCDM's six pose dofs
(``OBJTx`` ``OBJTy`` ``OBJTz`` slides, ``OBJRx`` ``OBJRy`` ``OBJRz`` hinges) or a free joint, the
object is a free rigid body (every GRAB object): DexBench simulates its ``object`` body as a rigid
asset (`dexbench.assets.objects.grab`) and any further joint (a lid on a child body, a seventh dof)
is read but not simulated. Otherwise the object is *articulated*: fixed at its base, the ``object``
body moved by the chain of joints above it (``door.xml``: ``frame`` → ``door`` (``door_hinge``) →
``latch`` (``latch``) → ``object``, the handle point). DexBench then simulates the MJCF itself
(`ArticulatedAsset`).

**Placement** (TCDM ``mj_models/objects.py``, ``suite/tcdm.py``): TCDM puts the first body of the
object's worldbody at ``TCDM_BASE_POS`` (0, 0, 0.2) with identity orientation, and its door task
then moves ``door/frame`` to ``BASE_POS["door"]``. World frame = DexBench's (table top z = 0).

**TCDM's defaults.** The object files include TCDM's ``envs/assets/common.xml``, which the shared
data lacks. Its settings that matter are restated here (`TCDM_DEFAULTS`): angles in radians
(MuJoCo's default is degrees: ``door_hinge`` ``range="0 1.57"`` would be 1.57°), joints
``limited`` with margin 0.01, armature 0.001, damping 0.05, frictionloss 0.001 unless the joint
says otherwise, geoms friction (1, 0.5, 0.01), margin 0.0005, density 1250.

**What is dropped** from the MJCF: the ``<include>``, textures and materials (their image files are
not in the shared data either: plain colours), and ``class`` / ``childclass`` attributes (TCDM's
classes set mesh-geom roles, which the articulated models here do not use). Mesh files are looked
up as ``tcdm_grab/objects/<object>/<file>`` (TCDM's ``../meshes/objects/<object>/<file>``).
"""

from __future__ import annotations

import functools
import hashlib
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from dexbench.assets.objects.catalogue import ObjectInfo
from dexbench.errors import AssetError
from dexbench.paths import data_root as default_data_root

SUBDIR = "tcdm_grab"
ID_PREFIX = "tcdm/"
SHORT_PREFIX = "tcdm_"
TRACKED_BODY = "object"
"""The body TCDM's reward and termination read (``<model>/object``)."""
TCDM_BASE_POS = (0.0, 0.0, 0.2)
"""m: where TCDM's ``object_generator`` puts an object model's first body (identity rotation)."""
BASE_POS = {"door": (-0.149568, 0.243598, 0.381253)}
"""m: TCDM's per-task placement of that body (``suite/tcdm.py``, the door task: ``door/frame``)."""
POSE_DOFS = (("OBJTx", "slide"), ("OBJTy", "slide"), ("OBJTz", "slide"),
             ("OBJRx", "hinge"), ("OBJRy", "hinge"), ("OBJRz", "hinge"))
"""TCDM's six pose dofs of a free object, in this order on its ``object`` body."""
QPOS_WIDTH = {"slide": 1, "hinge": 1, "ball": 4, "free": 7}
TCDM_DEFAULTS = """<compiler angle="radian"/><default>
<joint limited="true" margin="0.01" armature="0.001" damping="0.05" frictionloss="0.001"/>
<geom friction="1 0.5 0.01" margin="0.0005" density="1250"/></default>"""
"""TCDM ``envs/assets/common.xml``: its compiler and default joint and geom settings (module doc)."""
FIX = "set DEXBENCH_DATA to a folder with tcdm_grab/object_mjcf/"
_NAME_RE = re.compile(r"^[a-z0-9]+$")
_MESH_DIR = re.compile(r"(?:^|/)(?:meshes/objects|object_sim|objects)/(?P<obj>[a-z0-9]+)/(?P<file>[^/]+)$")


# ---------------------------------------------------------------------- joint layout
@dataclass(frozen=True)
class MjcfJoint:
    """One joint of an object MJCF: its name, type, body and qpos width (values in ``s_0``)."""

    name: str
    type: str  # slide | hinge | ball | free
    body: str

    @property
    def width(self) -> int:
        return QPOS_WIDTH[self.type]


@dataclass(frozen=True)
class JointLayout:
    """The joints of an object MJCF in qpos order, and what they mean (see the module doc).

    ``pose``: indices into ``joints`` of the six TCDM pose dofs (or the free joint) of the
    ``object`` body, empty for an articulated object; ``source``: the MJCF read, or a sentence
    saying the layout is TCDM's standard one (no MJCF to read).
    """

    joints: tuple[MjcfJoint, ...]
    pose: tuple[int, ...]
    source: str
    mjcf: Path | None = None

    @property
    def nq(self) -> int:
        """qpos values of the object (its part of ``s_0``)."""
        return sum(j.width for j in self.joints)

    @property
    def articulated(self) -> bool:
        """The ``object`` body is moved by a chain of joints, not by its own pose dofs."""
        return not self.pose

    @property
    def standard(self) -> bool:
        """Exactly TCDM's six pose dofs, nothing more (every shared GRAB object)."""
        return [(j.name, j.type) for j in self.joints] == list(POSE_DOFS)

    @property
    def extra(self) -> tuple[MjcfJoint, ...]:
        """The joints beyond the pose dofs (all of them for an articulated object)."""
        return tuple(j for i, j in enumerate(self.joints) if i not in self.pose)

    def describe(self) -> str:
        """``6 object dofs (OBJTx, ..., OBJRz) from <source>`` (for messages)."""
        names = ", ".join(j.name if j.width == 1 else f"{j.name}[{j.width}]" for j in self.joints)
        return f"{self.nq} object dofs ({names}) from {self.source}"


STANDARD_LAYOUT = JointLayout(
    tuple(MjcfJoint(n, t, TRACKED_BODY) for n, t in POSE_DOFS), tuple(range(6)),
    "TCDM's standard free-object joints (no object_mjcf/<object>.xml to read)")


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise AssetError(f"cannot parse {path} ({type(exc).__name__}: {exc}); restore the TCDM "
                         "object MJCF") from exc


def _body_joints(body: ET.Element) -> list[MjcfJoint]:
    name = body.get("name", "")
    out = []
    for child in body:
        if child.tag == "freejoint":
            out.append(MjcfJoint(child.get("name", f"{name}_free"), "free", name))
        elif child.tag == "joint":
            kind = child.get("type", "hinge")
            if kind not in QPOS_WIDTH:
                raise AssetError(f"joint {child.get('name')!r} of body {name!r} has type {kind!r}, "
                                 f"not one of {', '.join(QPOS_WIDTH)}")
            out.append(MjcfJoint(child.get("name", f"{name}_joint{len(out)}"), kind, name))
    return out


def _walk(body: ET.Element) -> list[MjcfJoint]:
    """Joints of ``body`` then of its child bodies, depth first (MuJoCo's qpos order)."""
    out = _body_joints(body)
    for child in body:
        if child.tag == "body":
            out += _walk(child)
    return out


@functools.lru_cache(maxsize=256)
def _layout_cached(path: str, size: int, mtime_ns: int) -> JointLayout:
    root = _parse(Path(path))
    world = root.find("worldbody")
    if world is None:
        raise AssetError(f"{path}: no <worldbody>; restore the TCDM object MJCF")
    joints = tuple(j for body in world if body.tag == "body" for j in _walk(body))
    on_object = [i for i, j in enumerate(joints) if j.body == TRACKED_BODY]
    kinds = [(joints[i].name, joints[i].type) for i in on_object]
    pose: tuple[int, ...] = ()
    if kinds[:6] == list(POSE_DOFS):
        pose = tuple(on_object[:6])
    elif kinds and kinds[0][1] == "free":
        pose = (on_object[0],)
    return JointLayout(joints, pose, path, Path(path))


def mjcf_joints(path: Path | str) -> JointLayout:
    """The joint layout of the object MJCF at ``path`` (memoised per size and mtime)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise AssetError(f"missing {p}: {FIX}") from exc
    return _layout_cached(str(p), st.st_size, st.st_mtime_ns)


def object_mjcf(name: str, data_root: Path | str | None | Literal["auto"] = "auto") -> Path | None:
    """``<data_root>/tcdm_grab/object_mjcf/<name>.xml`` when it exists, else None."""
    root = default_data_root() if data_root == "auto" else data_root
    if root is None:
        return None
    path = Path(root) / SUBDIR / "object_mjcf" / f"{name}.xml"
    return path if path.is_file() else None


def joint_layout(name: str, data_root: Path | str | None | Literal["auto"] = "auto") -> JointLayout:
    """The layout of object ``name``: its TCDM MJCF's, else `STANDARD_LAYOUT`."""
    path = object_mjcf(name, data_root)
    return STANDARD_LAYOUT if path is None else mjcf_joints(path)


# ---------------------------------------------------------------------- articulated assets
def parse_tcdm_name(name: str) -> str | None:
    """``"tcdm/door"`` or ``"tcdm_door"`` → ``"door"``; anything else → None."""
    for prefix in (ID_PREFIX, SHORT_PREFIX):
        if name.startswith(prefix) and _NAME_RE.match(name[len(prefix):]):
            return name[len(prefix):]
    return None


@dataclass(frozen=True, eq=False)
class ArticulatedAsset:
    """A fixed-base articulated TCDM object, simulated from its own MJCF (``xml``, processed as the
    module doc says; its first body at ``base_pos``, m, world). Its pose is that of the body
    ``tracked_body`` (TCDM's ``object``: the door's handle point), its state its ``joints``.

    The attributes the env's episode record reads of an `ObjectAsset` are here too:
    ``surface_points`` is the tracked body's origin (1, 3), ``visual_mesh`` the MJCF, no collision
    meshes; ``mass`` (kg) of all its bodies, ``bounding_radius`` (m) a nominal 5 cm.
    """

    info: ObjectInfo
    mjcf: Path
    xml: str
    base_pos: tuple[float, float, float]
    joints: JointLayout
    mass: float
    cache_key: str
    tracked_body: str = TRACKED_BODY
    surface_points: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    collision_meshes: tuple[Path, ...] = ()
    bounding_radius: float = 0.05
    rest_height: float = 0.0
    inertia: Any = None
    articulated: ClassVar[bool] = True

    @property
    def id(self) -> str:
        return self.info.id

    @property
    def source(self) -> str:
        return f"tcdm:{self.mjcf.name}"

    @property
    def mesh_kind(self) -> str:
        return "tcdm"

    @property
    def visual_mesh(self) -> Path:
        return self.mjcf

    def spec(self) -> Any:
        """The object's own `mujoco.MjSpec` (first body at ``base_pos``)."""
        import mujoco

        return mujoco.MjSpec.from_string(self.xml)

    def attach(self, spec: Any, prefix: str) -> None:
        """Attach the object to ``spec``'s world, its names prefixed ``prefix``."""
        spec.attach(self.spec(), prefix=prefix, frame=spec.worldbody.add_frame())


def _strip(root: ET.Element, name: str, mjcf: Path) -> None:
    """Drop includes, textures, materials and classes; point mesh files at ``objects/``."""
    objects = mjcf.parent.parent / "objects"
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in ("include", "texture", "material"):
                parent.remove(child)
    for elem in root.iter():
        for attr in ("material", "class", "childclass"):
            elem.attrib.pop(attr, None)
        if elem.tag == "mesh" and "file" in elem.attrib:
            m = _MESH_DIR.search(elem.get("file", "").replace("\\", "/"))
            path = objects / m["obj"] / m["file"] if m else None
            if path is None or not path.is_file():
                raise AssetError(f"{mjcf}: mesh {elem.get('file')!r} is not in {objects}/<object>/; "
                                 "restore the tcdm_grab objects")
            elem.set("file", str(path))


def _processed(name: str, mjcf: Path) -> tuple[str, tuple[float, float, float]]:
    root = _parse(mjcf)
    _strip(root, name, mjcf)
    for i, elem in enumerate(ET.fromstring(f"<x>{TCDM_DEFAULTS}</x>")):
        root.insert(i, elem)
    world = root.find("worldbody")
    first = next((b for b in world if b.tag == "body"), None) if world is not None else None
    if first is None:
        raise AssetError(f"{mjcf}: no body in <worldbody>; restore the TCDM object MJCF")
    base = BASE_POS.get(name, TCDM_BASE_POS)
    first.set("pos", " ".join(repr(float(v)) for v in base))
    for attr in ("quat", "euler", "axisangle", "xyaxes", "zaxis"):
        first.attrib.pop(attr, None)
    return ET.tostring(root, encoding="unicode"), base


@functools.lru_cache(maxsize=64)
def _load_cached(name: str, path: str, size: int, mtime_ns: int) -> ArticulatedAsset:
    import mujoco

    mjcf = Path(path)
    layout = mjcf_joints(mjcf)
    xml, base = _processed(name, mjcf)
    try:
        model = mujoco.MjSpec.from_string(xml).compile()
    except Exception as exc:
        raise AssetError(f"{mjcf} does not compile without TCDM's common.xml "
                         f"({str(exc).splitlines()[0]}); restore the TCDM object MJCF") from exc
    if TRACKED_BODY not in {model.body(i).name for i in range(model.nbody)}:
        raise AssetError(f"{mjcf}: no <body name=\"{TRACKED_BODY}\"> (the body TCDM tracks)")
    info = ObjectInfo(ycb_name=name, short=f"{SHORT_PREFIX}{name}", id=f"{ID_PREFIX}{name}",
                      extents_m=(0.0, 0.0, 0.0), mass_kg=float(model.body_mass[1:].sum()),
                      bounds_m=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), dexycb_index=0)
    key = hashlib.sha256(xml.encode()).hexdigest()
    return ArticulatedAsset(info, mjcf, xml, base, layout, info.mass_kg, key)


def load_articulated(name: str, data_root: Path | str | None | Literal["auto"] = "auto"
                     ) -> ArticulatedAsset:
    """The articulated TCDM object ``name`` (``door``; ``tcdm/door`` and ``tcdm_door`` work too)
    from ``<data_root>/tcdm_grab/object_mjcf/<name>.xml``; AssetError naming the fix otherwise
    (no such MJCF, or a free object, which is a GRAB asset)."""
    name = parse_tcdm_name(name) or name
    path = object_mjcf(name, data_root) if _NAME_RE.match(name) else None
    if path is None:
        raise AssetError(f"no TCDM object model tcdm_grab/object_mjcf/{name}.xml: {FIX}")
    if not mjcf_joints(path).articulated:
        raise AssetError(f"{path}: {name!r} is a free object (its 'object' body has TCDM's pose "
                         f"dofs): load it as grab/{name}")
    st = path.stat()
    return _load_cached(name, str(path.resolve()), st.st_size, st.st_mtime_ns)
