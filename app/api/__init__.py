"""The API layer: FastAPI routes, the WebSocket endpoints and auth; a thin shell over
:mod:`app.live` and :mod:`app.study`."""
