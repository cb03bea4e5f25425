"""Video sources a test controls: frames only when the test gives them, or none at all.

A module of its own (``tests/`` is on the path), shared by the hub's, the watch's and the
browser's tests.
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from app.video.frames import Frame


class GivenSource:
    """A camera that shows what the test hands it (:meth:`give`), when it hands it."""

    def __init__(self, name: str, *, width: int = 320, height: int = 180) -> None:
        self.name = name
        self.width, self.height = width, height
        self._frames: queue.Queue[Frame] = queue.Queue()
        self.index = 0
        self.opened = threading.Event()
        self.closed = threading.Event()

    def give(self, capture_s: float, shade: int = 128) -> Frame:
        image = np.full((self.height, self.width, 3), shade, dtype=np.uint8)
        frame = Frame(camera=self.name, image=image, capture_s=capture_s, index=self.index)
        self.index += 1
        self._frames.put(frame)
        return frame

    def open(self) -> None:
        self.opened.set()

    def read(self) -> Frame | None:
        try:
            return self._frames.get(timeout=0.05)
        except queue.Empty:
            return None

    def close(self) -> None:
        self.closed.set()


class MissingSource:
    """A camera that cannot be opened (a device that is not there)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def open(self) -> None:
        raise OSError("/dev/video-missing does not open: check that it exists")

    def read(self) -> Frame | None:  # pragma: no cover - never opened
        raise AssertionError("read before open")

    def close(self) -> None:  # pragma: no cover - never opened
        pass


class Collect:
    """A sink that keeps what it got and signals each frame (threading.Condition)."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []
        self.cond = threading.Condition()

    def push(self, frame: Frame) -> None:
        with self.cond:
            self.frames.append(frame)
            self.cond.notify_all()

    def wait_for(self, pred: object, timeout: float = 20.0) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: pred(self.frames), timeout):  # type: ignore[operator]
                raise AssertionError("the sink did not get the frames it waited for")


class MjpegCamera:
    """An IP camera the test controls: MJPEG over HTTP (``multipart/x-mixed-replace``) at
    ``url``, a picture every ``period_s`` while ``on`` is set, none while it is clear."""

    def __init__(self, *, period_s: float = 0.05, width: int = 320, height: int = 180) -> None:
        import http.server
        import socketserver

        import cv2

        camera = self
        self.on = threading.Event()
        self._stop = threading.Event()
        self.served = 0

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                k = 0
                while not camera._stop.is_set():
                    if not camera.on.wait(0.1):
                        continue
                    image = np.full((height, width, 3), 60 + (k * 5) % 120, dtype=np.uint8)
                    jpg = cv2.imencode(".jpg", image)[1].tobytes()
                    head = (
                        f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpg)}\r\n\r\n"
                    )
                    try:
                        self.wfile.write(head.encode() + jpg + b"\r\n")
                        self.wfile.flush()
                    except OSError:
                        return
                    camera.served += 1
                    k += 1
                    camera._stop.wait(period_s)

            def log_message(self, *_: object) -> None:
                pass

        class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
            daemon_threads = True

        self._server = Server(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}/video.mjpg"
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self._stop.set()
        self.on.set()
        self._server.shutdown()
        self._server.server_close()
