"""Object assets: the DexYCB catalogue, procedural meshes, real-mesh import, convex pieces.

``load_object("mustard")`` gives an :class:`ObjectAsset` (visual mesh, convex collision pieces,
mass, fixed surface samples), from the real YCB mesh when the data root has it, else procedural.
"""

from dexbench.assets.objects.asset import SURFACE_POINTS, ObjectAsset
from dexbench.assets.objects.catalogue import OBJECTS, ObjectInfo, lookup, short_names
from dexbench.assets.objects.decompose import COACD_SETTINGS, coacd_pieces
from dexbench.assets.objects.loader import build_procedural, clear_memory_cache, load_object
from dexbench.assets.objects.mesh_import import DEFAULT_DENSITY, import_ycb_mesh
from dexbench.assets.objects.procedural import GENERATOR_VERSION, object_parts, procedural_mesh

__all__ = [
    "COACD_SETTINGS",
    "DEFAULT_DENSITY",
    "GENERATOR_VERSION",
    "OBJECTS",
    "SURFACE_POINTS",
    "ObjectAsset",
    "ObjectInfo",
    "build_procedural",
    "clear_memory_cache",
    "coacd_pieces",
    "import_ycb_mesh",
    "load_object",
    "lookup",
    "object_parts",
    "procedural_mesh",
    "short_names",
]
