"""The simulated camera's renderer in a process of its own.

Why a process: rendering is a few hundred numpy calls a picture, and between them the thread
holds the GIL. Beside the control loop in one process, a renderer thread the OS has preempted
while it holds the GIL makes the loop wait for it; at a lower CPU priority (which a render
should have) it is preempted all the more. In its own process it shares no GIL with the
server, and its priority is only its own. The server sends what moves (one JSON line: a few
floats, and the scene when it changes) and reads the picture back from the process' output
(reads that let go of the GIL). A plain child (``python -m app.video.render_process``), not
``multiprocessing``: that would import the server's main module again in the child.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import struct
import subprocess
import sys
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from app.core.scene import Scene
from app.vision.camera_file import Intrinsics
from app.vision.synthetic import LiveRenderer, SimCamera

ANSWER_S = 10.0  # a picture takes milliseconds; the first, with the scene's set-up, ~0.5 s
HEADER = struct.Struct("<cI")  # b"P" and the picture's length, or b"E" and a message's


def _camera_json(camera: SimCamera) -> str:
    return json.dumps(
        {
            "name": camera.name,
            "base_T_cam": np.asarray(camera.base_T_cam).tolist(),
            "intrinsics": camera.intrinsics.model_dump(mode="json"),
            "width": camera.width,
            "height": camera.height,
        }
    )


def _camera_of(text: str) -> SimCamera:
    raw = json.loads(text)
    return SimCamera(
        name=raw["name"],
        base_T_cam=np.asarray(raw["base_T_cam"], dtype=np.float64),
        intrinsics=Intrinsics.model_validate(raw["intrinsics"]),
        width=int(raw["width"]),
        height=int(raw["height"]),
    )


def _read_exactly(out: IO[bytes], into: bytearray | memoryview) -> None:
    view = memoryview(into)
    got = 0
    while got < len(view):
        n = out.readinto(view[got:])  # type: ignore[attr-defined]
        if not n:
            raise OSError("the camera's renderer stopped")
        got += n


class RenderProcess:
    """One camera's renderer, started by :meth:`start`, asked by :meth:`render`."""

    def __init__(self, camera: SimCamera, *, nice: int | None) -> None:
        self.camera = camera
        self.nice = nice
        self._proc: subprocess.Popen[bytes] | None = None
        self._scene: Scene | None = None

    def start(self) -> None:
        """OSError when the process does not start."""
        cmd = [sys.executable, "-m", "app.video.render_process", _camera_json(self.camera)]
        cmd.append(str(self.nice) if self.nice is not None else "")
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._scene = None

    def render(self, scene: Scene, *, tip: Any, items: Any, gripper: bool) -> NDArray[np.uint8]:
        """The picture (a new, writable array). OSError when the renderer fails or is gone."""
        proc = self._proc
        if proc is None or proc.stdin is None or proc.stdout is None:
            raise OSError("the camera's renderer is not running")
        ask = {
            "scene": None if scene is self._scene else scene.model_dump(mode="json"),
            "tip": list(tip),
            "items": [list(p) for p in items],
            "gripper": bool(gripper),
        }
        try:
            proc.stdin.write(json.dumps(ask).encode() + b"\n")
            proc.stdin.flush()
            ready, _, _ = select.select([proc.stdout], [], [], ANSWER_S)
            if not ready:
                raise OSError(f"the camera's renderer did not answer in {ANSWER_S:.0f} s")
            head = bytearray(HEADER.size)
            _read_exactly(proc.stdout, head)
            kind, n = HEADER.unpack(head)
            body = bytearray(n)
            _read_exactly(proc.stdout, body)
        except (BrokenPipeError, ConnectionError, ValueError) as exc:
            raise OSError(f"the camera's renderer stopped ({exc})") from exc
        if kind != b"P":
            raise OSError(body.decode(errors="replace"))
        self._scene = scene
        cam = self.camera
        return np.frombuffer(body, dtype=np.uint8).reshape(cam.height, cam.width, 3)

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.stdin is not None:
            with contextlib.suppress(OSError):
                proc.stdin.close()  # the child's end of input: it exits
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(2.0)
        if proc.stdout is not None:
            proc.stdout.close()


def main(argv: list[str]) -> int:
    """The renderer's loop: one picture per line of input, until the input ends."""
    camera = _camera_of(argv[0])
    if len(argv) > 1 and argv[1] and hasattr(os, "setpriority"):
        nice = int(argv[1])
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, max(nice, os.getpriority(os.PRIO_PROCESS, 0)))
    out = sys.stdout.buffer
    renderer: LiveRenderer | None = None
    for line in sys.stdin.buffer:
        try:
            ask = json.loads(line)
            if ask["scene"] is not None or renderer is None:
                renderer = LiveRenderer(Scene.model_validate(ask["scene"]), camera)
            image = renderer.render(tip=ask["tip"], items=ask["items"], gripper=ask["gripper"])
            body, kind = image.tobytes(), b"P"
        except Exception as exc:  # said to the server, which says it once
            body, kind = f"the camera's renderer failed: {exc}".encode(), b"E"
        out.write(HEADER.pack(kind, len(body)) + body)
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
