"""Cost of recording a trial's camera video and of the MCAP file's scene (issue 37).

- The recorder's CPU per frame: one 1280x720 camera (a frame of the simulator's rendered view,
  shifted each frame so the encoder has motion to code) through :class:`TrialVideo` at 30 fps.
- What the recorder does to another thread: a thread that sleeps 1 ms at a time (as the control
  loop waits for its deadlines) and notes the gaps between its wake-ups, idle and while the
  recorder encodes; PyAV lets go of the GIL while it converts and encodes, so what is left is
  the machine's CPU, shared. The idle run is the same run's reference.
- The MCAP file's ``/scene``: CPU per sample of building it, beside the file without it.

    .venv/bin/python -m bench --only video_record [--quick]
"""

from __future__ import annotations

import io
import tempfile
import threading
import time
from dataclasses import dataclass

import numpy as np

from app.core.scene import Scene
from app.video.frames import Frame
from app.video.recording import TrialVideo
from app.vision.synthetic import default_rig, render_view


@dataclass(frozen=True)
class _T0:
    t: float = 0.0
    lateness_ms: float = 0.0


def _gaps(during: threading.Event, stop: threading.Event, out: list[float]) -> None:
    last = time.perf_counter()
    while not stop.is_set():
        time.sleep(0.001)
        now = time.perf_counter()
        if during.is_set():
            out.append(now - last)
        last = now


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] * 1e3 if s else float("nan")


def _record(frames: list[np.ndarray]) -> tuple[float, dict[str, object]]:
    """CPU seconds of the whole process to record ``frames`` pushed at 30 fps; the summary."""
    with tempfile.TemporaryDirectory() as d:
        rec = TrialVideo(d, clock=lambda: 0.0)
        rec.begin(1)
        rec.sample(_T0())
        c0 = time.process_time()
        for k, img in enumerate(frames):
            rec.push(Frame("bench", img, k / 30, k))
            time.sleep(1 / 30)
        summary = rec.end()
        assert summary is not None
        return time.process_time() - c0, summary


def run(quick: bool = False) -> list[tuple[str, str]]:
    n = 60 if quick else 150
    img = render_view(Scene(), default_rig()[0], seed=0).image[..., ::-1].copy()
    frames = [np.roll(img, 7 * k, axis=1) for k in range(n)]
    rows: list[tuple[str, str]] = []
    # another thread's wake-ups, idle (the reference) and while recording at 30 fps
    stop, during, idle, busy = threading.Event(), threading.Event(), [], []
    recorded: list[tuple[float, dict[str, object]]] = []
    works = ((idle, lambda: time.sleep(n / 30)), (busy, lambda: recorded.append(_record(frames))))
    for out, work in works:
        probe = threading.Thread(target=_gaps, args=(during, stop, out))
        probe.start()
        during.set()
        work()
        during.clear()
        stop.set()
        probe.join()
        stop.clear()
    ((cpu, summary),) = recorded
    cams = summary["cameras"]
    assert isinstance(cams, dict)
    rows.append(
        (
            f"recorder, {img.shape[1]}x{img.shape[0]} at 30 fps, {n} frames: CPU per frame",
            f"{cpu / n * 1e3:.2f} ms ({cams['bench']['dropped']} dropped)",
        )
    )
    rows.append(
        (
            "a 1 ms sleeper's gaps p50 / p99 / max, while recording",
            f"{_pct(busy, 0.5):.2f} / {_pct(busy, 0.99):.2f} / {max(busy) * 1e3:.2f} ms",
        )
    )
    rows.append(
        (
            "  the same, idle (reference)",
            f"{_pct(idle, 0.5):.2f} / {_pct(idle, 0.99):.2f} / {max(idle) * 1e3:.2f} ms",
        )
    )
    from app.control.paradigms import preset
    from app.episode.trial import run_trial
    from app.lab.mcap_export import write_mcap_to

    samples = run_trial(
        preset("fixed-assistance"), seed=3, max_time_s=20.0 if quick else 60.0
    ).samples
    for label, scene in (("with /scene", Scene()), ("without (reference)", None)):
        buf = io.BytesIO()
        c0 = time.process_time()
        write_mcap_to(buf, samples, scene=scene)
        per = (time.process_time() - c0) / len(samples) * 1e6
        size = len(buf.getvalue()) / len(samples)
        rows.append(
            (
                f"MCAP of {len(samples)} samples {label}: CPU, bytes per sample",
                f"{per:.0f} us, {size:.0f} B",
            )
        )
    return rows
