"""The 3D viewer of a result: ``drawover view OUT.glb`` (docs/viewer.md).

:mod:`~drawover.viewer.scene` finds what the page shows beside the file (the drawing camera, the drawings, the
shot's frame numbers); :mod:`~drawover.viewer.server` serves the page and the file on 127.0.0.1 with a session
token, as the editor does; :mod:`~drawover.viewer.command` is the CLI command. The page (``static/``) is
three.js r187, vendored with its licence (``static/three/``): nothing is fetched at run time.
``static/scene3d.js`` is the viewer itself, shared with the editor's 3D pane.
"""
