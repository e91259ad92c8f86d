"""IDOL Avatars: one photo -> an animatable 3D Gaussian avatar on an SMPL-X rig (Blender 4.2+ extension).

Importing this package does nothing (no bpy, no torch), so `python -m idol_blender.runner`
works in a plain Python too. Blender calls register()/unregister(); the classes live in
`registration.py`. idol_core is the wheel the extension zip lists in its manifest (Blender
installs it into its extensions site-packages) or, from a repo checkout, the checkout root
put on sys.path by `paths.activate_idol_core()` before anything imports it.
See README.md in this folder for the layout.
"""


def register() -> None:
    from . import paths

    paths.activate_idol_core()
    from . import registration

    registration.register()


def unregister() -> None:
    from . import registration

    registration.unregister()
