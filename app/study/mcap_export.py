"""A recorded trial as an MCAP file, so it opens in Foxglove (or any MCAP tool).

Channels carry JSON messages with JSON-schema: ``/tip``, ``/tip_true``, ``/desired``,
``/command``, ``/goal`` and ``/force`` (x, y, z in the base frame, z down, metres or newtons),
``/phase`` (phase, item, buttons, holding), ``/items`` (cube positions and states) and
``/paradigm`` (name and the effective alpha). Log times are the trial's start plus the sample
time, in nanoseconds.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterable

from mcap.writer import CompressionType, Writer

from app.study.samples import Sample

_XYZ: dict[str, object] = {
    "x": {"type": "number"},
    "y": {"type": "number"},
    "z": {"type": "number"},
}
_VEC: dict[str, object] = {"type": "object", "properties": _XYZ}
_SCHEMAS: dict[str, dict[str, object]] = {
    "sgm.Vector3": {"title": "sgm.Vector3", **_VEC},
    "sgm.Phase": {
        "title": "sgm.Phase",
        "type": "object",
        "properties": {
            "phase": {"type": "string"},
            "item": {"type": "integer"},
            "gripper": {"type": "boolean"},
            "grasped": {"type": "boolean"},
            "holding": {"type": ["integer", "null"]},
        },
    },
    "sgm.Items": {
        "title": "sgm.Items",
        "type": "object",
        "properties": {
            "items": {
                "type": "array",
                "items": {"type": "object", "properties": {**_XYZ, "status": {"type": "string"}}},
            }
        },
    },
    "sgm.Paradigm": {
        "title": "sgm.Paradigm",
        "type": "object",
        "properties": {"name": {"type": "string"}, "alpha": _VEC, "stiffness": {"type": "number"}},
    },
}
VECTOR_TOPICS = ("tip", "tip_true", "desired", "command", "goal", "force")
TOPICS = (*(f"/{t}" for t in VECTOR_TOPICS), "/phase", "/items", "/paradigm")


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def _vec(v: tuple[float, float, float]) -> dict[str, float | None]:
    return {"x": _num(v[0]), "y": _num(v[1]), "z": _num(v[2])}


def write_mcap(
    samples: Iterable[Sample], *, start_ns: int = 0, metadata: dict[str, str] | None = None
) -> bytes:
    """The MCAP bytes of one trial's samples."""
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start(profile="", library="sgm-console")
    schema_ids = {
        name: w.register_schema(name=name, encoding="jsonschema", data=json.dumps(s).encode())
        for name, s in _SCHEMAS.items()
    }
    ch: dict[str, int] = {}
    for t in VECTOR_TOPICS:
        ch[t] = w.register_channel(f"/{t}", "json", schema_ids["sgm.Vector3"])
    ch["phase"] = w.register_channel("/phase", "json", schema_ids["sgm.Phase"])
    ch["items"] = w.register_channel("/items", "json", schema_ids["sgm.Items"])
    ch["paradigm"] = w.register_channel("/paradigm", "json", schema_ids["sgm.Paradigm"])
    if metadata:
        w.add_metadata("trial", metadata)

    def put(name: str, ns: int, seq: int, msg: object) -> None:
        w.add_message(
            ch[name], log_time=ns, data=json.dumps(msg).encode(), publish_time=ns, sequence=seq
        )

    for seq, s in enumerate(samples):
        ns = start_ns + round(s.t * 1e9)
        for t in VECTOR_TOPICS:
            put(t, ns, seq, _vec(getattr(s, t)))
        put(
            "phase",
            ns,
            seq,
            {
                "phase": s.phase,
                "item": s.item,
                "gripper": s.gripper,
                "grasped": s.grasped,
                "holding": None if s.holding is None else s.holding + 1,
            },
        )
        items = [{**_vec(p), "status": st} for p, st in zip(s.items, s.item_status, strict=True)]
        put("items", ns, seq, {"items": items})
        put(
            "paradigm",
            ns,
            seq,
            {"name": s.paradigm, "alpha": _vec(s.alpha), "stiffness": _num(s.stiffness)},
        )
    w.finish()
    return buf.getvalue()
