"""A trial's recorded video on disk: where its files are, their frame times, their packets.

Each trial has a folder ``trial_<id>/`` under the video folder (``Settings.video_dir``) with,
per camera, ``<camera><suffix>`` (H.264 in fragmented MP4, or VP9 in WebM) and
``<camera>.times.csv``, one row per frame in the file: ``frame`` (0, 1, ... in the file),
``index`` (the source's frame number: a gap is a frame dropped before it reached the file),
``capture_s`` (time.monotonic when captured) and ``t`` (seconds on the trial's sample clock,
the time the stream's pts also carries). ``video.json`` says the format and, per camera, the
frames written and dropped.

Readers (the export, the MCAP file, the replay page) only read; the writer is
:mod:`app.video.recording`.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

TIMES_HEADER = ("frame", "index", "capture_s", "t")
SUMMARY = "video.json"
SUFFIXES = (".mp4", ".webm")
# a camera's name becomes a file name: letters, digits, '-', '_' and '.' only, not leading '.'
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")


def safe_name(camera: str) -> str:
    """The camera's name as it may stand in a file name (anything else becomes ``_``)."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", camera)[:64].lstrip(".") or "camera"
    assert _NAME.fullmatch(name)
    return name


def trial_dir(root: str | Path, trial_id: int) -> Path:
    return Path(root) / f"trial_{int(trial_id)}"


@dataclass(frozen=True, slots=True)
class CameraVideo:
    """One camera's file of one trial and its times."""

    camera: str
    path: Path

    @property
    def times_path(self) -> Path:
        return self.path.with_name(self.camera + ".times.csv")

    @property
    def foxglove_format(self) -> str:
        """The ``format`` of foxglove.CompressedVideo its packets are given in."""
        return "h264" if self.path.suffix == ".mp4" else "vp9"

    @property
    def mime(self) -> str:
        return "video/mp4" if self.path.suffix == ".mp4" else "video/webm"


def trial_videos(root: str | Path | None, trial_id: int) -> list[CameraVideo]:
    """The cameras recorded with the trial, by name (none: no folder, or no video recorded)."""
    if root is None:
        return []
    folder = trial_dir(root, trial_id)
    if not folder.is_dir():
        return []
    found = [
        CameraVideo(p.stem, p)
        for p in folder.iterdir()
        if p.suffix in SUFFIXES and _NAME.fullmatch(p.stem) and p.stat().st_size > 0
    ]
    return sorted(found, key=lambda v: v.camera)


def remove_trial(root: str | Path | None, trial_id: int) -> None:
    """Delete the trial's video (its samples were deleted: a discard, a withdrawal)."""
    if root is not None:
        shutil.rmtree(trial_dir(root, trial_id), ignore_errors=True)


@dataclass(frozen=True, slots=True)
class FrameTime:
    frame: int
    index: int
    capture_s: float
    t: float


def read_times(video: CameraVideo) -> list[FrameTime]:
    """The frame times of one camera's file, in file order (empty if there is no sidecar).
    A row not yet whole (the trial still records) ends the list."""
    if not video.times_path.is_file():
        return []
    out: list[FrameTime] = []
    with video.times_path.open(newline="") as f:
        for r in csv.DictReader(f):
            try:
                x = FrameTime(
                    int(r["frame"]), int(r["index"]), float(r["capture_s"]), float(r["t"])
                )
            except (TypeError, ValueError):
                break
            out.append(x)
    return out


def read_summary(root: str | Path, trial_id: int) -> dict[str, object]:
    """``video.json`` of the trial (the format, frames written and dropped), or ``{}``."""
    path = trial_dir(root, trial_id) / SUMMARY
    try:
        out = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return out if isinstance(out, dict) else {}


@dataclass(frozen=True, slots=True)
class Packet:
    """One encoded frame as Foxglove's CompressedVideo takes it."""

    t: float  # trial time (s), from the stream's pts
    data: bytes  # h264: Annex B, with SPS/PPS before each key frame; vp9: one frame
    key: bool


def packets(video: CameraVideo) -> Iterator[Packet]:
    """The file's frames in order, without decoding them: H.264 rewritten from MP4's
    length-prefixed form to Annex B (the bitstream filter puts SPS and PPS before each IDR,
    as Foxglove asks), VP9 as stored."""
    import av

    with av.open(str(video.path)) as container:
        stream = container.streams.video[0]
        bsf = None
        if video.foxglove_format == "h264":
            bsf = av.bitstream.BitStreamFilterContext("h264_mp4toannexb", stream)
        for raw in container.demux(stream):
            if raw.size == 0 or raw.pts is None:  # the demuxer's flush packet
                continue
            for p in bsf.filter(raw) if bsf is not None else [raw]:
                assert p.pts is not None and p.time_base is not None
                yield Packet(float(p.pts * p.time_base), bytes(p), bool(p.is_keyframe))
