"""The frame stamp survives real video compression: VP8 and H.264 through PyAV at the bit rate
cap, the simulated camera's pictures, scaled to the stream's size."""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
import pytest

from app.core.scene import Scene
from app.video import stamp
from app.vision.synthetic import LiveRenderer, default_rig, scaled


def _pictures(n: int, width: int, height: int) -> list[np.ndarray]:
    scene = Scene()
    r = LiveRenderer(scene, scaled(default_rig(table_z=scene.table_z)[0], width, height))
    items = [scene.item_center(i) for i in range(len(scene.items))]
    return [r.render(tip=(0.01 * k, 0.0, 0.5), items=items, gripper=False) for k in range(n)]


def test_drawn_and_read_back_in_the_pixels() -> None:
    img = np.zeros((360, 640, 3), dtype=np.uint8)
    for t in (0.0, 1.2345, 4_000_000.25, 2**32 / 1000 + 0.5):
        stamp.draw(img, t)
        assert stamp.read(img) == stamp.stamp_ms(t)
    assert stamp.read(np.full((360, 640, 3), 128, dtype=np.uint8)) is None  # no stamp
    assert stamp.age_ms(stamp.stamp_ms(10.0), 10.25) == 250.0
    assert stamp.age_ms(2**32 - 5, 0.005) == 10.0  # across the wrap


@pytest.mark.parametrize(
    ("codec", "width", "height"), [("libvpx", 320, 180), ("libx264", 640, 360)]
)
def test_survives_a_real_encode_and_decode(codec: str, width: int, height: int) -> None:
    enc = av.CodecContext.create(codec, "w")
    enc.width, enc.height, enc.pix_fmt = width, height, "yuv420p"
    enc.time_base = Fraction(1, 90_000)
    enc.framerate = Fraction(15, 1)  # the rate control's budget per frame comes from it
    enc.bit_rate = 300_000  # below the default cap: the stamp must outlive a starved stream
    enc.options = (
        {"deadline": "realtime", "cpu-used": "8"}
        if codec == "libvpx"
        else {
            "preset": "ultrafast",
            "tune": "zerolatency",
        }
    )
    dec = av.CodecContext.create({"libvpx": "vp8", "libx264": "h264"}[codec], "r")
    times = [1000.0 + k / 15 for k in range(12)]
    decoded: list[int | None] = []
    for k, (t, img) in enumerate(zip(times, _pictures(len(times), width, height), strict=True)):
        stamp.draw(img, t)
        frame = av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p")
        frame.pts = k * 6000
        for packet in [*enc.encode(frame), *([] if k < len(times) - 1 else enc.encode(None))]:
            for out in dec.decode(packet):
                decoded.append(stamp.read(out.reformat(format="rgb24").to_ndarray()))
    assert decoded == [stamp.stamp_ms(t) for t in times]
