"""The trial's video and scene in its exports: the MCAP file's Foxglove channels, read back with
the ``mcap`` reader and decoded against the schemas the file carries, and the session zip."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import av
import pytest
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import Message
from mcap.reader import make_reader
from video_stamps import frame, stamp_of

from app.control.paradigms import preset
from app.core.scene import Scene
from app.episode.trial import TrialResult, run_trial
from app.lab.export import TrialExport, session_zip
from app.lab.mcap_export import write_mcap_to
from app.video.files import CameraVideo, read_times, trial_videos
from app.video.recording import TrialVideo

START_NS = 2_000_000_000


@dataclass(frozen=True)
class _S:
    t: float
    lateness_ms: float = 0.0


@pytest.fixture(scope="module")
def run() -> TrialResult:
    return run_trial(preset("fixed-assistance"), seed=3, rate_hz=20.0, max_time_s=4.0)


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> CameraVideo:
    """Frame k captured at 0.1 k s into the trial: 30 frames over 3 s."""
    root = tmp_path_factory.mktemp("video")
    rec = TrialVideo(root, clock=lambda: 50.0)
    rec.begin(1)
    rec.sample(_S(0.0))  # the trial's t = 0 is monotonic 50.0
    for k in range(30):
        rec.push(frame(k, 50.0 + 0.1 * k))
    rec.end()
    (v,) = trial_videos(root, 1)
    return v


def _decoder(schema_data: bytes, name: str) -> type[Message]:
    """The message class of ``name`` built from the schema stored in the file alone."""
    pool = descriptor_pool.DescriptorPool()
    for f in FileDescriptorSet.FromString(schema_data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_mcap_carries_the_scene_and_the_video(
    run: TrialResult, video: CameraVideo, tmp_path: Path
) -> None:
    scene = Scene()
    path = tmp_path / "trial.mcap"
    with path.open("wb") as f:
        write_mcap_to(f, run.samples, start_ns=START_NS, scene=scene, videos=[video])
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/sample", "/scene", "/video/cam_1"}
        times: dict[str, list[int]] = {t: [] for t in topics}
        decoded: dict[str, list[Message]] = {t: [] for t in topics}
        last = 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert message.log_time >= last  # written in log-time order
            last = message.log_time
            times[channel.topic].append(message.log_time)
            if channel.topic != "/sample":
                assert schema is not None and schema.encoding == "protobuf"
                assert channel.message_encoding == "protobuf"
                cls = _decoder(schema.data, schema.name)
                decoded[channel.topic].append(cls.FromString(message.data))
    assert topics["/scene"].schema_id != topics["/video/cam_1"].schema_id
    # one scene per sample, at the sample's time
    assert times["/scene"] == times["/sample"]
    assert times["/sample"] == [START_NS + round(s.t * 1e9) for s in run.samples]
    first, end = decoded["/scene"][0], decoded["/scene"][-1]
    assert first.DESCRIPTOR.full_name == "foxglove.SceneUpdate"
    ids = [e.id for e in end.entities]
    assert ids == ["robot", "cubes", "targets", "goal", "assistance"]
    robot, cubes, targets, goal, _ = end.entities
    assert len(robot.lines[0].points) == 2 and len(cubes.cubes) == len(scene.items)
    assert len(targets.cylinders) == len(scene.targets)
    tip = run.samples[-1].tip_true
    assert robot.lines[0].points[1].x == pytest.approx(tip[0])
    assert robot.lines[0].points[1].y == pytest.approx(-tip[1])  # the z-up world frame
    assert goal.spheres[0].pose.position.z == pytest.approx(0.76 - run.samples[-1].goal[2])
    assert end.entities[0].timestamp.ToNanoseconds() == times["/scene"][-1]
    # the blue assistance arrow, along the force the law pushes with
    s, u = run.samples[-1], end
    assert any(s.force) and len(u.entities[4].arrows) == 1
    arrow = u.entities[4].arrows[0]
    q = arrow.pose.orientation  # +x turned onto the force's direction (world frame)
    x_axis = (1 - 2 * (q.y**2 + q.z**2), 2 * (q.x * q.y + q.w * q.z), 2 * (q.x * q.z - q.w * q.y))
    norm = sum(f * f for f in s.force) ** 0.5
    world = (s.force[0] / norm, -s.force[1] / norm, -s.force[2] / norm)
    assert x_axis == pytest.approx(world, abs=1e-6)
    assert arrow.shaft_length + arrow.head_length == pytest.approx(0.03 * norm)
    # the video: a message per frame, at the frame's trial time, h264 in Annex B
    frames = read_times(video)
    assert times["/video/cam_1"] == [START_NS + round(x.t * 1e9) for x in frames]
    assert frames[5].t == pytest.approx(0.5)
    msgs = decoded["/video/cam_1"]
    assert {m.format for m in msgs} == {"h264"} and {m.frame_id for m in msgs} == {"cam_1"}
    assert msgs[0].data.startswith(b"\x00\x00\x00\x01")
    # the messages decode back to the pictures, each on its own as Foxglove's decoder gets it
    codec = av.CodecContext.create("h264", "r")
    pictures = [f for m in msgs for f in codec.decode(av.Packet(m.data))]
    pictures += codec.decode(None)
    assert [stamp_of(p.to_ndarray(format="rgb24")) for p in pictures] == [k % 10 for k in range(30)]


def test_session_zip_holds_each_cameras_file_and_times(
    run: TrialResult, video: CameraVideo
) -> None:
    t = TrialExport(1, 0, "fixed-assistance", 0, "completed", 2, {}, run.samples, videos=[video])
    z = zipfile.ZipFile(io.BytesIO(session_zip({"id": 1}, [t], [])))
    stem = "trials/trial_01_fixed-assistance_1"
    assert z.read(f"{stem}.cam_1.mp4") == video.path.read_bytes()
    assert z.getinfo(f"{stem}.cam_1.mp4").compress_type == zipfile.ZIP_STORED
    assert z.read(f"{stem}.cam_1.times.csv") == video.times_path.read_bytes()
    assert b'"frames": 30' in z.read(f"{stem}.video.json")
    modes = {(i.external_attr >> 16) & 0o7777 for i in z.infolist()}
    assert modes == {0o644}
