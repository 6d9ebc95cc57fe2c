"""GRAB objects (TCDM / object_sim meshes in ``<data_root>/tcdm_grab/``) as object assets.

Layout read: ``tcdm_grab/objects/<name>/`` (object_sim: ``assets.xml`` declares the meshes,
``body.xml`` the geoms, ``objects/common.xml`` the default classes; visual ``*.stl`` and convex
``contact<N>.stl`` pieces, metres) and ``tcdm_grab/object_mjcf/<name>.xml`` (TCDM's own object model,
meshes from the same object_sim folder).

Frame: the asset frame is the object *body* frame of TCDM's object model, the frame whose
orientation TCDM's trajectories give (``object_orientation`` = MuJoCo ``xquat`` of that body). So the
geometry description is read from TCDM's ``object_mjcf/<name>.xml`` when it exists, else from
object_sim's ``assets.xml`` + ``body.xml``. The two agree for every object the TCDM trajectories use
except ``toothpaste`` (object_sim's ``body.xml`` turns it by euler (1.57, 0, 0); TCDM does not, and
the trajectories rest on the table in TCDM's frame) and the visual split of ``lightbulb``. Every mesh
scale (``<mesh scale>``, ``<default><mesh scale>``) and geom ``pos``/``quat``/``euler`` is applied to
the vertices, so the asset geometry is in metres in that body frame. Primitive decoration geoms of
object_sim (boxes, cylinders) are not part of TCDM's models and are skipped (listed in the manifest).

Mass (*choice*, documented): density × volume of the convex contact pieces, the way MuJoCo gives
TCDM's objects their mass (TCDM's visual geoms have ``mass="0"``). The density is read from the MJCF
defaults: ``objects/common.xml`` sets ``density="1250"`` on class ``object_col``; TCDM's own
``common.xml`` (not in the shared data) sets the same 1250 on ``object_contact`` and globally, so
``TCDM_CLASS_DENSITY`` = 1250. Only when no default gives one is ``FALLBACK_DENSITY`` (1000 kg/m³)
used. ``com`` (manifest) is the centre of mass of those pieces in the body frame: TCDM's
``object_translation`` is that point in world (TCDM compares it with MuJoCo ``xipos``).

Names: ``grab_objects()`` lists the folder names (``hammer``); the asset's short name is
``grab_<name>`` (YCB already has banana, bowl, mug, scissors), its id ``grab/<name>``.
"""

from __future__ import annotations

import functools
import os
import re
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh

from dexbench.assets.cache import build_once, read_manifest
from dexbench.assets.objects.asset import ObjectAsset, asset_from_entry, write_entry
from dexbench.assets.objects.catalogue import ObjectInfo
from dexbench.errors import AssetError
from dexbench.paths import cache_dir
from dexbench.paths import data_root as default_data_root

SUBDIR = "tcdm_grab"
ID_PREFIX = "grab/"
SHORT_PREFIX = "grab_"
IMPORTER_VERSION = 1
"""Bump when the import pipeline changes: it is part of the cache key."""
FALLBACK_DENSITY = 1000.0
"""kg/m³, *choice*: used only for a contact geom whose MJCF (attribute or defaults) gives none."""
TCDM_CLASS_DENSITY = 1250.0
"""kg/m³: ``density`` of TCDM's ``object_contact`` default class (TCDM ``envs/assets/common.xml``,
which the shared data does not include); object_sim's ``object_col`` class says the same."""
CONTACT_CLASSES = ("object_col", "object_contact")
"""Default classes that mark a geom as a collision piece (object_sim, TCDM)."""
MAX_EXTENT_M = 3.0
"""A mesh larger than this (m) is taken as not in metres (GRAB's largest, ``human``, is 1.8 m)."""
FIX = "set DEXBENCH_DATA to a folder with tcdm_grab/ (objects/<name>/, object_mjcf/)"

_NAME_RE = re.compile(r"^[a-z0-9]+$")


# ---------------------------------------------------------------------- names and folders
def parse_grab_name(name: str) -> str | None:
    """``"grab/hammer"`` or ``"grab_hammer"`` → ``"hammer"``; anything else → None."""
    for prefix in (ID_PREFIX, SHORT_PREFIX):
        if name.startswith(prefix) and _NAME_RE.match(name[len(prefix):]):
            return name[len(prefix):]
    return None


def grab_root(data_root: Path | str | None | Literal["auto"] = "auto") -> Path:
    """``<data_root>/tcdm_grab``; AssetError when there is no data root or no such folder."""
    root = default_data_root() if data_root == "auto" else data_root
    if root is None:
        raise AssetError(f"GRAB objects need the shared data (no data root): {FIX}")
    folder = Path(root) / SUBDIR
    if not folder.is_dir():
        raise AssetError(f"missing folder {folder}: {FIX}")
    return folder


def grab_objects(data_root: Path | str | None | Literal["auto"] = "auto") -> list[str]:
    """Sorted names of the GRAB objects with a folder ``tcdm_grab/objects/<name>/`` holding a
    ``body.xml`` (e.g. ``hammer``); [] when there is no data."""
    try:
        folder = grab_root(data_root) / "objects"
        entries = list(os.scandir(folder))
    except (AssetError, OSError):
        return []
    return sorted(e.name for e in entries
                  if e.is_dir() and _NAME_RE.match(e.name) and (Path(e.path) / "body.xml").is_file())


# ---------------------------------------------------------------------- MJCF geometry description
@dataclass(frozen=True)
class GeomPart:
    """One mesh geom of the object: ``file`` in ``scale`` placed at ``pos`` (m) / ``quat`` (wxyz)
    in the object body frame. ``density`` (kg/m³) is set for collision pieces only."""

    name: str
    file: Path
    role: Literal["visual", "contact"]
    scale: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    refpos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    refquat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    density: float | None = None


@dataclass(frozen=True)
class GeometrySpec:
    """What the MJCF says about an object: its mesh geoms, which file described them, and the
    geoms skipped (non-mesh decorations)."""

    name: str
    mjcf: str  # "tcdm" (object_mjcf/<name>.xml) or "object_sim" (objects/<name>/body.xml)
    files: tuple[Path, ...]  # the xml files read
    parts: tuple[GeomPart, ...]
    skipped: tuple[str, ...]


def _floats(text: str | None, n: int, where: str, default: tuple[float, ...]) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise AssetError(f"{where}: expected {n} numbers, got {text!r}; fix the MJCF")
    return vals


def _parse_xml(path: Path) -> ET.Element:
    if not path.is_file():
        raise AssetError(f"missing {path}: {FIX}")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise AssetError(f"cannot parse {path} ({exc}): restore it from the tcdm_grab data") from exc


def _default_classes(common: Path) -> dict[str, dict[str, dict[str, str]]]:
    """``class -> {"geom": attrs, "mesh": attrs}`` of the ``<default>`` tree of ``common``, with
    nested classes inheriting from their parents; the unnamed top class is ``"main"``."""
    out: dict[str, dict[str, dict[str, str]]] = {}
    if not common.is_file():
        return out
    root = _parse_xml(common)

    def walk(elem: ET.Element, inherited: dict[str, dict[str, str]]) -> None:
        name = elem.get("class", "main")
        mine = {k: dict(v) for k, v in inherited.items()}
        for child in elem:
            if child.tag in ("geom", "mesh"):
                mine.setdefault(child.tag, {}).update(child.attrib)
        out[name] = mine
        for child in elem:
            if child.tag == "default":
                walk(child, mine)

    for top in root.iter("default"):
        if top in {d for parent in root.iter("default") for d in parent}:
            continue  # nested: reached through its parent
        walk(top, {})
    return out


def _euler_quat(euler: tuple[float, ...]) -> tuple[float, float, float, float]:
    """MuJoCo default ``eulerseq="xyz"`` (intrinsic, axes move with the frame), radians."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("XYZ", euler).as_quat(scalar_first=True)
    return tuple(float(v) for v in q)  # type: ignore[return-value]


def _mesh_file(obj_dir: Path, file_attr: str, where: str) -> Path:
    """Map an MJCF mesh path (``../object_sim/<obj>/x.stl``, ``../meshes/objects/<obj>/x.stl``) to
    ``objects/<obj>/x.stl`` in the shared data."""
    ref = Path(file_attr)
    if ref.suffix.lower() != ".stl":
        raise AssetError(f"{where}: mesh {file_attr!r} is not an .stl; only STL meshes are supported")
    folder = ref.parent.name or obj_dir.name
    if not _NAME_RE.match(folder):
        raise AssetError(f"{where}: mesh path {file_attr!r} names no object folder; fix the MJCF")
    return obj_dir.parent / folder / ref.name


def _geometry_from(
    name: str, obj_dir: Path, mjcf: str, xml_files: tuple[Path, ...], mesh_root: ET.Element,
    geoms: list[ET.Element], childclass: str, classes: Mapping[str, Mapping[str, Mapping[str, str]]],
    compiler_angle: str,
) -> GeometrySpec:
    where = str(xml_files[-1])
    meshes: dict[str, ET.Element] = {}
    for m in mesh_root.iter("mesh"):
        if "file" in m.attrib:
            meshes[m.get("name") or Path(m.get("file", "")).stem] = m
    parts: list[GeomPart] = []
    skipped: list[str] = []
    tcdm_classes = {"object_visual": {"geom": {"type": "mesh", "mass": "0"}},
                    "object_contact": {"geom": {"type": "mesh", "density": str(TCDM_CLASS_DENSITY)}}}
    for i, g in enumerate(geoms):
        cls = g.get("class", childclass)
        defaults = classes.get(cls) or tcdm_classes.get(cls) or classes.get("main") or {}
        gattr = {**classes.get("main", {}).get("geom", {}), **defaults.get("geom", {}), **g.attrib}
        gname = g.get("name", f"geom{i}")
        if gattr.get("type", "sphere") != "mesh" or "mesh" not in gattr:
            skipped.append(gname)
            continue
        mesh = meshes.get(gattr["mesh"])
        if mesh is None:
            raise AssetError(f"{where}: geom {gname!r} uses mesh {gattr['mesh']!r}, which no <mesh> "
                             "declares; restore the object's assets.xml")
        mattr = {**classes.get("main", {}).get("mesh", {}), **defaults.get("mesh", {}), **mesh.attrib}
        for unsupported in ("axisangle", "xyaxes", "zaxis", "fromto"):
            if unsupported in g.attrib:
                raise AssetError(f"{where}: geom {gname!r} uses {unsupported}=, which this importer "
                                 "does not read; use pos/quat/euler")
        quat = _floats(g.get("quat"), 4, f"{where} geom {gname} quat", (1.0, 0.0, 0.0, 0.0))
        if "euler" in g.attrib:
            euler = _floats(g.get("euler"), 3, f"{where} geom {gname} euler", (0.0, 0.0, 0.0))
            if compiler_angle == "degree":
                euler = tuple(np.radians(euler))
            quat = _euler_quat(euler)
        is_contact = cls in CONTACT_CLASSES
        density = None
        if is_contact:
            raw = gattr.get("density")
            density = float(raw) if raw is not None else FALLBACK_DENSITY
        parts.append(GeomPart(
            name=gname,
            file=_mesh_file(obj_dir, mattr["file"], where),
            role="contact" if is_contact else "visual",
            scale=_floats(mattr.get("scale"), 3, f"{where} mesh {gattr['mesh']} scale", (1.0, 1.0, 1.0)),
            pos=_floats(g.get("pos"), 3, f"{where} geom {gname} pos", (0.0, 0.0, 0.0)),
            quat=quat,  # type: ignore[arg-type]
            refpos=_floats(mattr.get("refpos"), 3, f"{where} mesh refpos", (0.0, 0.0, 0.0)),
            refquat=_floats(mattr.get("refquat"), 4, f"{where} mesh refquat", (1.0, 0.0, 0.0, 0.0)),
            density=density,
        ))
    if not any(p.role == "contact" for p in parts):
        raise AssetError(f"{where}: no contact geoms (class object_col/object_contact) for {name!r}; "
                         "restore the object's body.xml")
    return GeometrySpec(name, mjcf, xml_files, tuple(parts), tuple(skipped))


def geometry_spec(
    name: str,
    data_root: Path | str | None | Literal["auto"] = "auto",
    mjcf: Literal["auto", "tcdm", "object_sim"] = "auto",
) -> GeometrySpec:
    """Read the MJCF description of GRAB object ``name`` (no mesh is loaded).

    ``mjcf="auto"``: TCDM's ``object_mjcf/<name>.xml`` when present (the frame of the TCDM
    trajectories), else object_sim's ``objects/<name>/assets.xml`` + ``body.xml``.
    """
    root = grab_root(data_root)
    obj_dir = root / "objects" / name
    if not _NAME_RE.match(name) or not obj_dir.is_dir():
        raise AssetError(f"no GRAB object folder {obj_dir}: {FIX}")
    common = root / "objects" / "common.xml"
    classes = _default_classes(common)
    angle = "radian"
    if common.is_file():
        comp = _parse_xml(common).find("compiler")
        if comp is not None:
            angle = comp.get("angle", "degree")
    tcdm_xml = root / "object_mjcf" / f"{name}.xml"
    if mjcf == "tcdm" or (mjcf == "auto" and tcdm_xml.is_file()):
        doc = _parse_xml(tcdm_xml)
        comp = doc.find("compiler")
        if comp is not None and comp.get("angle"):
            angle = comp.get("angle", angle)
        body = next((b for b in doc.iter("body") if b.get("name") == "object"), None)
        if body is None:
            raise AssetError(f"{tcdm_xml}: no <body name=\"object\">; restore the TCDM object MJCF")
        asset = doc.find("asset")
        return _geometry_from(name, obj_dir, "tcdm", (tcdm_xml,), asset if asset is not None else doc,
                              list(body.findall("geom")), "main", classes, angle)
    assets_xml, body_xml = obj_dir / "assets.xml", obj_dir / "body.xml"
    assets, body = _parse_xml(assets_xml), _parse_xml(body_xml)
    # object.xml puts body.xml inside <body childclass="grab">.
    return _geometry_from(name, obj_dir, "object_sim", (assets_xml, body_xml), assets,
                          list(body.iter("geom")), "grab", classes, angle)


# ---------------------------------------------------------------------- mesh build
def _load_part(part: GeomPart) -> trimesh.Trimesh:
    if not part.file.is_file():
        raise AssetError(f"missing mesh {part.file}: {FIX}")
    try:
        mesh = trimesh.load(part.file, force="mesh", process=False)
    except Exception as exc:
        raise AssetError(f"cannot read mesh {part.file} ({exc}): restore it from the tcdm_grab data") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) < 4:
        raise AssetError(f"mesh {part.file} has no usable triangles: restore it from the tcdm_grab data")
    from scipy.spatial.transform import Rotation

    v = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(part.scale)
    if part.refpos != (0.0, 0.0, 0.0) or part.refquat != (1.0, 0.0, 0.0, 0.0):
        # MuJoCo: the mesh frame is (refpos, refquat) in the file's frame.
        v = Rotation.from_quat(part.refquat, scalar_first=True).inv().apply(v - np.asarray(part.refpos))
    v = Rotation.from_quat(part.quat, scalar_first=True).apply(v) + np.asarray(part.pos)
    if float(np.ptp(v, axis=0).max()) > MAX_EXTENT_M:
        raise AssetError(f"mesh {part.file} spans {np.ptp(v, axis=0).max():.1f} m: not in metres? "
                         "fix the mesh or its <mesh scale>")
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def _stamps(files: list[Path]) -> list[tuple[str, int, int]]:
    out = []
    for f in files:
        st = f.stat()
        out.append((str(f), st.st_size, st.st_mtime_ns))
    return out


#: GRAB objects that are solids of revolution (scored with ADD-S, as the catalogue's
#: ``symmetric``): checked on the shipped meshes (3000 surface samples; rotations of 30–135° about
#: the symmetry axis keep the closest-point distance at the sampling floor, within 0.3 mm) —
#: ``apple`` (0.8 mm above it), the boxes, the mugs (handles) and the toothbrush are not.
GRAB_SYMMETRIC = frozenset({
    "bowl", "cup", "cylinderlarge", "cylindermedium", "cylindersmall", "flashlight", "flute",
    "lightbulb", "spherelarge", "spheremedium", "spheresmall", "toruslarge", "torusmedium",
    "torussmall", "waterbottle", "wineglass",
})


def grab_info(name: str, bounds: Any, mass: float) -> ObjectInfo:
    """The catalogue record of GRAB object ``name`` (bounds in m, object frame; mass in kg)."""
    lo, hi = (tuple(float(x) for x in b) for b in bounds)
    size = tuple(h - lo_ for lo_, h in zip(lo, hi, strict=True))
    return ObjectInfo(
        ycb_name=name,
        short=f"{SHORT_PREFIX}{name}",
        id=f"{ID_PREFIX}{name}",
        extents_m=size,
        mass_kg=float(mass),
        bounds_m=(lo, hi),  # type: ignore[arg-type]
        dexycb_index=0,
        symmetric=name in GRAB_SYMMETRIC,
    )


def _build(spec: GeometrySpec, tmp: Path) -> dict:
    from dexbench.assets.objects.mesh_import import clean_mesh

    t0 = time.perf_counter()
    visuals = [_load_part(p) for p in spec.parts if p.role == "visual"]
    contacts = [(p, _load_part(p)) for p in spec.parts if p.role == "contact"]
    pieces, masses, coms, volumes = [], [], [], []
    for part, mesh in contacts:
        try:
            hull = trimesh.convex.convex_hull(mesh.vertices)
        except Exception as exc:
            raise AssetError(f"contact piece {part.file} has no convex hull ({exc}): restore it") from exc
        vol = abs(float(hull.volume))
        if not vol > 0:
            raise AssetError(f"contact piece {part.file} encloses no volume: restore it")
        pieces.append(hull)
        volumes.append(vol)
        masses.append(float(part.density) * vol)  # type: ignore[arg-type]
        coms.append(np.asarray(hull.center_mass, dtype=np.float64))
    mass = float(sum(masses))
    com = (np.asarray(masses)[:, None] * np.asarray(coms)).sum(axis=0) / mass
    visual = clean_mesh(trimesh.util.concatenate(visuals)) if visuals else \
        trimesh.util.concatenate(pieces)
    return write_entry(
        tmp,
        source=f"grab:{spec.mjcf}",
        visual=visual,
        pieces=pieces,
        mass=mass,
        extra={
            "object": f"{ID_PREFIX}{spec.name}",
            "mjcf": spec.mjcf,
            "mjcf_files": [str(f) for f in spec.files],
            "com": com.tolist(),
            "volume": float(sum(volumes)),
            "densities": sorted({float(p.density) for p, _ in contacts}),  # type: ignore[arg-type]
            "parts": [{"name": p.name, "file": str(p.file), "role": p.role, "scale": p.scale,
                       "pos": p.pos, "quat": p.quat} for p in spec.parts],
            "skipped_geoms": list(spec.skipped),
            "build_seconds": time.perf_counter() - t0,
        },
    )


@functools.lru_cache(maxsize=256)
def _load_cached(name: str, data_root: str, mjcf: str, cache: str, stamps: tuple) -> ObjectAsset:
    key = {"kind": "grab", "importer": IMPORTER_VERSION, "object": name, "mjcf": mjcf,
           "files": [list(s) for s in stamps], "fallback_density": FALLBACK_DENSITY,
           "tcdm_density": TCDM_CLASS_DENSITY}
    # The MJCF is parsed only when the entry has to be built: a cached load reads the manifest.
    entry, manifest = build_once(
        "objects", key, lambda tmp: _build(geometry_spec(name, data_root, mjcf), tmp)  # type: ignore[arg-type]
    )
    return asset_from_entry(grab_info(name, manifest["bounds"], manifest["mass"]), entry, manifest)


def load_grab_object(
    name: str,
    data_root: Path | str | None | Literal["auto"] = "auto",
    mjcf: Literal["auto", "tcdm", "object_sim"] = "auto",
) -> ObjectAsset:
    """The asset of GRAB object ``name`` (``hammer``; ``grab/hammer`` and ``grab_hammer`` work too).

    Geometry in metres in TCDM's object body frame (see the module doc); collision = the convex
    ``contact*.stl`` pieces; mass = MJCF density × piece volume (kg). Built once into the cache
    (key: importer version and size + mtime of every file of the object folder, the TCDM MJCF and
    ``common.xml``), so a later load stats those files and reads only the manifest.
    """
    name = parse_grab_name(name) or name
    root = grab_root(data_root)
    obj_dir = root / "objects" / name
    if not _NAME_RE.match(name) or not obj_dir.is_dir():
        raise AssetError(f"no GRAB object folder {obj_dir}: {FIX}")
    files = sorted(p for p in obj_dir.iterdir() if p.is_file())
    for extra in (root / "objects" / "common.xml", root / "object_mjcf" / f"{name}.xml"):
        if extra.is_file():
            files.append(extra)
    return _load_cached(name, str(root.parent.resolve()), mjcf, str(cache_dir()), tuple(_stamps(files)))


def object_com(asset: ObjectAsset) -> np.ndarray:
    """Centre of mass (m, object frame) of a GRAB asset's contact pieces, from its manifest (the
    point TCDM's ``object_translation`` tracks); computed from the pieces when the manifest lacks it."""
    manifest = read_manifest(asset.visual_mesh.parent) or {}
    if "com" in manifest:
        return np.asarray(manifest["com"], dtype=np.float64)
    pieces = [trimesh.load(str(p), force="mesh") for p in asset.collision_meshes]
    vols = np.array([abs(p.volume) for p in pieces])
    return (vols[:, None] * np.array([p.center_mass for p in pieces])).sum(0) / vols.sum()


def clear_memory_cache() -> None:
    """Forget in-process results of :func:`load_grab_object` (the disk cache is kept)."""
    _load_cached.cache_clear()
