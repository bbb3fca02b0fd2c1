"""``drawover batch``: stylize and render many shots on a Dask cluster (docs/batch.md).

:mod:`.inputs` says when a shot's outputs are up to date, :mod:`.folders` where each shot's outputs go,
:mod:`.tasks` is what the workers run, :mod:`.runner` the client that hands out the work and writes the
outputs, :mod:`.command` the command line.
"""
