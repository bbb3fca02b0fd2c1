"""The draw-over editor: a local web app (``drawover edit SHOT.json``).

The server (:mod:`drawover.editor.server`) is a thin FastAPI layer over :class:`~drawover.editor.session.Session`,
which keeps the shot as a dict plus caches and calls the same library functions as the CLI. The client is
plain HTML, CSS and ES modules in ``static/`` (no build step); frames are rendered on the server.
"""
