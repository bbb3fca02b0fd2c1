"""drawover: turn an animator's 2D draw-overs into 3D animation."""

from drawover.errors import BadFileError, BadShotError, DrawoverError, SolverError

__version__ = "0.1.0"

__all__ = ["BadFileError", "BadShotError", "DrawoverError", "SolverError", "__version__"]
