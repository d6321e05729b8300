# TEMPORARY re-export for the merge; the lead deletes this file.
from .collision import has_self_collision, model_scene, octree_scene, raw_mesh_scene  # noqa: F401
