"""Async shell the Udacity simulator connects to: a sans-I/O protocol session, an ASGI app
served by uvicorn on port 4567, and /healthz. The only package that imports uvicorn."""
