"""Headless data generation in Blender (imports bpy; used by `runner dataset` / `runner render-scans`).

- scene.py     the render scene: subject mesh + texture + material, lighting, ring camera, renderers
- generate.py  synthetic subjects: shards, atomic subject folders, resume, index, progress
- scans.py     user scans (obj / glb / ply) rendered into the same layout

Nothing is imported here at package import time; import the submodules.
"""
