"""The Blender add-on (``addon/``, which runs inside Blender and never imports drawover) and its zip builder."""
