"""drawover: turn an animator's 2D draw-overs into 3D animation."""

import os as _os

# numba's OpenMP threads spin at the end of every parallel loop by default. When the cores are busy with other
# work (a DCC app, a render, a test run), a loop then waits for a thread that is not scheduled: measured on
# 2 cores under load, 13-25 ms for a 1 ms kernel. Sleeping threads cost microseconds when the machine is
# idle. Set before numba loads its OpenMP runtime (at the first parallel kernel); a value you set is kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from drawover.errors import BadFileError, BadShotError, DrawoverError, SolverError  # noqa: E402

__version__ = "0.1.0"

__all__ = ["BadFileError", "BadShotError", "DrawoverError", "SolverError", "__version__"]
