"""A raw viser client for the tests: what a browser on the 3D view sends and reads.

A module of its own (``tests/`` is on the path), not conftest: ``from conftest import`` finds
whichever conftest module was imported last in a whole run.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator


def viser_camera_message() -> bytes:
    """What a browser sends viser first, its camera: viser counts a client from then on."""
    import msgspec

    return msgspec.msgpack.encode(
        {
            "type": "ViewerCameraMessage",
            "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (0.0, -1.25, 0.75),
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 480,
            "image_width": 640,
            "look_at": (0.0, 0.0, 0.5),
            "up_direction": (0.0, 0.0, 1.0),
        }
    )


def viser_subprotocol() -> str:
    import viser

    return f"viser-v{viser.__version__}"


@contextlib.contextmanager
def viser_watcher(port: int) -> Iterator[None]:
    """A viser client on the 3D view's ``port`` (raw, on loopback) while the block runs, as a
    browser: it sends its camera, then reads what viser sends and drops it. The view redraws
    only while somebody watches."""
    import websockets
    from websockets.sync.client import connect

    protocol = websockets.Subprotocol(viser_subprotocol())
    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[protocol], open_timeout=30)
    ws.send(viser_camera_message())

    def drain() -> None:
        with contextlib.suppress(Exception):
            for _ in ws:
                pass

    reader = threading.Thread(target=drain, name="viser-watcher", daemon=True)
    reader.start()
    try:
        yield
    finally:
        ws.close()
        reader.join(timeout=10)
