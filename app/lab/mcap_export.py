"""A recorded trial as an MCAP file, so it replays in Foxglove (or any MCAP tool).

Three kinds of channel, all on one clock: log times are the trial's start plus the trial time,
in nanoseconds.

- ``/sample``: one JSON message per control tick holding every field of the sample, with the
  JSON schema ``sgm.Sample``. Both are derived from ``Sample``'s fields
  (:data:`app.episode.samples.SCHEMA`), so the file carries what the CSV and the database
  carry: vectors as ``{x, y, z}`` in the base frame (z down, metres or newtons), NaN as null,
  ``holding`` 1-based, ``items`` as ``[{x, y, z, status}, ...]``. In Foxglove, plot e.g.
  ``/sample.tip.x``.
- ``/scene``: per tick a ``foxglove.SceneUpdate`` (protobuf, Foxglove's published schema) for
  the 3D panel: the robot's body, the gripper, the cubes, the targets, the goal and the blue
  assistance arrow, in the ``world`` frame (z up) of app/lab/mcap_scene.py.
- ``/video/<camera>``: per recorded frame a ``foxglove.CompressedVideo`` for the image panel:
  ``h264`` in Annex B (SPS and PPS before each key frame; no B-frames), or ``vp9``, as the trial
  was recorded (app/video), taken from the file as it is, not encoded again.
"""

from __future__ import annotations

import heapq
import io
import json
from collections.abc import Iterable, Iterator, Sequence
from typing import IO

from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from app.core.scene import Scene
from app.episode.samples import SCHEMA, Sample
from app.lab.mcap_scene import scene_update, timestamp
from app.video.files import CameraVideo, packets

TOPIC = "/sample"
SCENE_TOPIC = "/scene"
VIDEO_TOPIC = "/video/"  # + the camera's name
TOPICS = (TOPIC,)
SCHEMA_NAME = "sgm.Sample"


def descriptor_set(file: FileDescriptor) -> bytes:
    """The protobuf schema MCAP stores for a message: its file and every file it imports."""
    out = FileDescriptorSet()
    seen: set[str] = set()

    def add(f: FileDescriptor) -> None:
        if f.name not in seen:
            seen.add(f.name)
            for dep in f.dependencies:
                add(dep)
            f.CopyToProto(out.file.add())

    add(file)
    return out.SerializeToString()


def write_mcap(
    samples: Iterable[Sample], *, start_ns: int = 0, metadata: dict[str, str] | None = None
) -> bytes:
    """The MCAP bytes of one trial's samples."""
    buf = io.BytesIO()
    write_mcap_to(buf, samples, start_ns=start_ns, metadata=metadata)
    return buf.getvalue()


Message = tuple[int, int, bytes]  # log time (ns), channel, data


def write_mcap_to(
    out: IO[bytes],
    samples: Iterable[Sample],
    *,
    start_ns: int = 0,
    metadata: dict[str, str] | None = None,
    scene: Scene | None = None,
    videos: Sequence[CameraVideo] = (),
) -> None:
    """One trial as MCAP written to ``out`` (a file: a long trial never sits whole in memory):
    its samples, with ``scene`` (the trial's layout) their ``/scene`` too, and each of
    ``videos`` as its camera's channel, all in log-time order."""
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="sgm-console")
    schema = json.dumps(SCHEMA.json_schema(SCHEMA_NAME)).encode()
    schema_id = w.register_schema(name=SCHEMA_NAME, encoding="jsonschema", data=schema)
    channel = w.register_channel(TOPIC, "json", schema_id)
    scene_channel = None
    if scene is not None:
        sid = w.register_schema(
            name=SceneUpdate.DESCRIPTOR.full_name,
            encoding="protobuf",
            data=descriptor_set(SceneUpdate.DESCRIPTOR.file),
        )
        scene_channel = w.register_channel(SCENE_TOPIC, "protobuf", sid)
    streams: list[Iterator[Message]] = []
    if videos:
        vid = w.register_schema(
            name=CompressedVideo.DESCRIPTOR.full_name,
            encoding="protobuf",
            data=descriptor_set(CompressedVideo.DESCRIPTOR.file),
        )
        for v in videos:
            cid = w.register_channel(VIDEO_TOPIC + v.camera, "protobuf", vid)
            streams.append(_video(v, cid, start_ns))
    if metadata:
        w.add_metadata("trial", metadata)

    def ticks() -> Iterator[Message]:
        for s in samples:
            ns = start_ns + round(s.t * 1e9)
            yield ns, channel, json.dumps(SCHEMA.to_json(s)).encode()
            if scene_channel is not None:
                update = scene_update(s, scene, ns=ns)  # type: ignore[arg-type]
                yield ns, scene_channel, update.SerializeToString()

    seqs: dict[int, int] = {}
    for ns, cid, data in heapq.merge(ticks(), *streams, key=lambda m: m[0]):
        seq = seqs[cid] = seqs.get(cid, -1) + 1
        w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=seq)
    w.finish()


def _video(v: CameraVideo, channel: int, start_ns: int) -> Iterator[Message]:
    for p in packets(v):
        ns = start_ns + round(p.t * 1e9)
        msg = CompressedVideo(
            timestamp=timestamp(ns), frame_id=v.camera, data=p.data, format=v.foxglove_format
        )
        yield ns, channel, msg.SerializeToString()


def read_mcap(data: bytes) -> list[Sample]:
    """The samples of an MCAP file written by :func:`write_mcap`, in order."""
    reader = make_reader(io.BytesIO(data))
    messages = reader.iter_messages(topics=[TOPIC], log_time_order=False)  # as written
    return [SCHEMA.from_json(json.loads(m.data)) for _, _, m in messages]
