"""Training data (no bpy): the HuGe100K camera ring, synthetic subject recipes shared with the
Blender runner, the HuGe100K-compatible writer / readers and the training Dataset. See
docs/DATASET.md.

- cameras.py    the 24-view ring (OpenCV world-to-camera, SMPL-X world), scaled to any resolution
- synthetic.py  subject recipes (shape, pose, clothing, skin, lighting) -> posed clothed mesh + texture
- garments.py   garment rules, UV painting, clothing offsets; patterns.py fabrics and palettes
- regions.py    body parts from skinning weights, landmarks, fabric coordinates
- uvraster.py   UV-layout rasterisation (texel -> face + barycentrics)
- huge100k.py   our layout (writer, index, split) and readers for ours and the authors'; HuGe100KDataset
- scans.py      placing scans and moving SMPL-X parameters with them
- sheet.py      contact sheets
"""
