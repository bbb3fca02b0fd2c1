"""``drawover batch SHOT.json... --out DIR [--scheduler ADDRESS] [--workers N]`` (docs/batch.md)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

from drawover.errors import BadFileError, DrawoverError


def add_parser(sub) -> None:
    """Add the ``batch`` command to the ``drawover`` subparsers ``sub``."""
    b = sub.add_parser("batch", help="stylize and render many shots on a Dask cluster (local by default)")
    b.add_argument("shots", type=Path, nargs="+", metavar="SHOT", help="shot files (drawover.shot/1 JSON)")
    b.add_argument("--out", type=_out_folder, required=True,
                   help="folder of the shots' output folders, OUT/<shot name>/ (as drawover stylize writes them)")
    b.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a cluster on this machine)")
    b.add_argument("--workers", type=_count, default=None, metavar="N",
                   help="local cluster: worker processes, one thread each (default: the CPU cores)")
    b.add_argument("--chunk-frames", type=_count, default=None, metavar="N",
                   help="frames per render task (rounded up to a multiple of 16; default: two tasks per worker)")
    b.add_argument("--force", action="store_true", help="run every shot, even those whose outputs are up to date")
    b.add_argument("--no-render", action="store_true", help="skip frames and preview.mp4")
    b.add_argument("--no-progress", action="store_true", help="no progress bars; one line per shot")


def _out_folder(text: str) -> Path:
    if not text.strip():  # Path("") is the current folder
        raise argparse.ArgumentTypeError("is empty; name the output folder, e.g. --out shots_out")
    return Path(text)


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return n


def run(args: argparse.Namespace) -> int:
    """Run the batch; 0 if every shot was written or up to date, 2 if some failed (1 if one crashed)."""
    if args.scheduler is not None and args.workers is not None:
        raise DrawoverError("--workers is for the local cluster; a running scheduler has its own workers")
    # before distributed is imported, here and in the local workers: each failure is reported as one line
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "critical")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise DrawoverError("drawover batch needs Dask: pip install 'drawover[batch]' "
                            "(dask[distributed])") from None  # fmt: skip
    from drawover.batch.runner import BatchSettings, run_batch

    settings = BatchSettings(render=not args.no_render, force=args.force, chunk_frames=args.chunk_frames,
                             progress=not args.no_progress)  # fmt: skip
    with _terminate_as_exit(), _client(args.scheduler, args.workers) as client:
        outcomes = run_batch(args.shots, args.out, client, settings)
    counts = {k: sum(o.status == k for o in outcomes) for k in ("ok", "skipped", "failed")}
    print(f"drawover batch: {counts['ok']} written, {counts['skipped']} up to date, {counts['failed']} failed "
          f"(of {len(outcomes)} shots) in {args.out}")  # fmt: skip
    failed = [o for o in outcomes if o.status == "failed"]
    for o in failed:
        print(f"  failed {o.shot}: {o.message}", file=sys.stderr)
    if any(o.crashed for o in failed):
        return 1
    return 2 if failed else 0


@contextlib.contextmanager
def _terminate_as_exit() -> Iterator[None]:
    """SIGTERM ends the batch as Ctrl-C does: the folder being written is deleted, the cluster closed (exit 143)."""

    def stop(signum, frame):
        print("drawover: terminated; the shot being written was left as it was before", file=sys.stderr)
        raise SystemExit(128 + signum)

    try:
        before = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


class _client:
    """A Dask client of ``address``, or of a new local cluster of ``n`` single-threaded worker processes."""

    def __init__(self, address: str | None, n: int | None) -> None:
        self.address, self.n = address, n
        self.cluster = self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        if self.address is not None:
            try:
                self.client = Client(self.address, timeout="10s")
            except (OSError, TimeoutError, ValueError) as e:
                raise BadFileError(f"--scheduler {self.address}: cannot connect ({' '.join(str(e).split())}); "
                                   "check that the scheduler runs and the address is right") from None  # fmt: skip
            return self.client
        n = self.n or len(os.sched_getaffinity(0))
        try:
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        except BaseException:  # Ctrl-C or SIGTERM while the workers start: stop those that did
            self.__exit__()
            raise
        return self.client

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
