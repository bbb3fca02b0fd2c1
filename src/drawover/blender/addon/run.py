"""Run the installed ``drawover`` command (its path from the add-on's preferences); its failure becomes one line."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


class DrawoverRunError(Exception):
    """drawover could not be started, or it stopped with an error; the message is its one-line reason."""


def find_drawover(configured: str) -> str:
    """The drawover executable: the preference when set, else ``drawover`` on the PATH."""
    if configured.strip():
        path = Path(os.path.expanduser(configured.strip()))
        if path.is_dir():
            path = path / ("drawover.exe" if os.name == "nt" else "drawover")
        if not path.is_file():
            raise DrawoverRunError(
                f"the drawover command {str(path)!r} does not exist; set its path in the add-on's preferences"
            )
        return str(path)
    found = shutil.which("drawover")
    if found is None:
        raise DrawoverRunError(
            "no drawover command on the PATH; install drawover (pip install drawover) and set the path to its "
            "'drawover' command in the add-on's preferences (Edit › Preferences › Add-ons › drawover)"
        )
    return found


def run_drawover(executable: str, args: list[str], cwd: Path, timeout_s: float = 3600.0) -> str:
    """Run ``drawover ARGS`` in ``cwd``; return its standard output.

    Raises
    ------
    DrawoverRunError
        With drawover's own one-line message (its last line on stderr) when it exits with an error.
    """
    try:
        done = subprocess.run(
            [executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except OSError as e:
        raise DrawoverRunError(f"could not start {executable!r}: {e.strerror or e}") from None
    except subprocess.TimeoutExpired:
        raise DrawoverRunError(f"drawover {args[0]} did not finish within {timeout_s:.0f} s") from None
    if done.returncode != 0:
        lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
        reason = lines[-1] if lines else f"exit status {done.returncode}"
        raise DrawoverRunError(f"drawover {args[0]}: {reason}")
    return done.stdout
