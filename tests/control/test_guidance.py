"""Guidance laws as registered units (issue 33): the registry, the corridor law (the worked
example of docs/extending.md) on every path, and a lab's law from an installed package."""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.control import guidance
from app.control.guidance.corridor import (
    CorridorForce,
    CorridorParams,
    corridor_force,
)
from app.control.haptics import law_dict, law_from_dict, law_of
from app.control.mapping import DEFAULT_MAPPINGS
from app.control.paradigms import ParadigmError, blended
from app.control.tick import ControlConfig, TickInput, initial, tick
from app.devices.haptic.mapping import BridgeMapping
from app.devices.haptic.render import LocalRenderer
from app.episode.batch import run_batch, stack
from app.episode.params import ParameterError, apply, parameter_paths
from app.episode.trial import run_trial
from app.operators.human import PROFILES
from app.sim.world import SimParams

ROOT = Path(__file__).resolve().parents[2]
CORRIDOR = blended([0.0, 0.0, 0.0], "corridor")
CONFIG = ControlConfig()
STILL = (0.0, 0.0, 0.0)  # a velocity
coord = st.floats(-0.4, 0.4, allow_nan=False)
points = st.tuples(coord, coord, st.floats(0.2, 0.7, allow_nan=False))


# the registry ------------------------------------------------------------------------------


def test_the_built_in_laws_and_one_error_for_an_unknown_one() -> None:
    assert guidance.names()[:4] == ("none", "assist-as-needed", "fixed", "corridor")
    with pytest.raises(guidance.GuidanceError, match="'magic'; choose one of none, assist-as-"):
        guidance.get("magic")
    with pytest.raises(ParadigmError, match=r"unknown guidance 'magic'.*corridor"):
        blended([0, 0, 0], "magic")


def test_a_law_that_cannot_be_registered_is_refused() -> None:
    class Clash:
        name, key = "other", "aan"  # assist-as-needed's key

        def defaults(self) -> None: ...
        def start(self) -> None: ...
        def step(self) -> None: ...
        def in_force(self) -> None: ...
        def from_wire(self) -> None: ...

    with pytest.raises(guidance.GuidanceError, match="'assist-as-needed' \\(key 'aan'\\)"):
        guidance.register(Clash())  # type: ignore[arg-type]
    with pytest.raises(guidance.GuidanceError, match="key must be an identifier"):
        guidance.register(replace_attrs(Clash(), key="a.b"))
    bare = type("Bare", (), {"name": "bare", "key": "bare"})()
    with pytest.raises(guidance.GuidanceError, match="lacks defaults, start, step"):
        guidance.register(bare)
    assert "other" not in guidance.names() and "bare" not in guidance.names()


def replace_attrs(obj: Any, **kw: Any) -> Any:
    for k, v in kw.items():
        setattr(obj, k, v)
    return obj


def test_a_laws_parameters_are_paths_and_a_bad_value_is_refused() -> None:
    paths = parameter_paths()
    assert {"corridor.k", "corridor.f_max", "corridor.damping", "aan.k_max", "fixed.b"} <= set(
        paths
    )
    config, _, _ = apply(ControlConfig(), SimParams(), {"corridor.k": 40, "aan.k_max": 60})
    assert config.laws["corridor"].k == 40.0 and config.laws["aan"].k_max == 60.0
    with pytest.raises(ParameterError, match=re.escape("corridor.k: k must be >= 0, got -1.0")):
        apply(ControlConfig(), SimParams(), {"corridor.k": -1.0})
    with pytest.raises(ParameterError, match=re.escape("valid paths: corridor.k, corridor.f_max")):
        apply(ControlConfig(), SimParams(), {"corridor.kk": 1.0})


def test_a_study_file_with_an_unknown_law_or_a_bad_value_is_one_error(tmp_path: Path) -> None:
    from app.experiments.spec import StudyFileError, load_study

    head = 'name = "x"\nreps = 1\noperators = ["naive"]\n'
    bad = {
        'paradigms = [{alpha = [0, 0, 0], guidance = "corrido"}]\n': (
            "paradigms.0.ParadigmSpec.guidance: unknown guidance 'corrido'; choose one of none, "
        ),
        'paradigms = ["msae"]\nfixed = {"corridor.k" = -1.0}\n': (
            "fixed: corridor.k: k must be >= 0, got -1.0"
        ),
    }
    for body, message in bad.items():
        path = tmp_path / "x.toml"
        path.write_text(head + body)
        with pytest.raises(StudyFileError, match=re.escape(message)):
            load_study(path)


# the corridor's force ----------------------------------------------------------------------


@given(s=points, g=points, p=points)
def test_the_corridor_pulls_back_onto_the_segment(s: Any, g: Any, p: Any) -> None:
    k, f_max = 100.0, 7.0
    params = CorridorParams(k=k, f_max=f_max)
    f = corridor_force(s, g, p, STILL, params)
    size = math.sqrt(sum(x * x for x in f))
    assert size <= f_max + 1e-12
    moved = tuple(a + b / k * 1e-3 for a, b in zip(p, f, strict=True))  # a small step along f
    after = corridor_force(s, g, moved, STILL, params)  # type: ignore[arg-type]
    assert math.sqrt(sum(x * x for x in after)) <= size + 1e-9  # closer to the segment
    u = tuple(b - a for a, b in zip(s, g, strict=True))
    if size < f_max and sum(x * x for x in u) > 1e-6:
        # inside the segment's span the force is -k d, with d perpendicular to the segment
        t = sum((c - a) * b for a, b, c in zip(s, u, p, strict=True)) / sum(x * x for x in u)
        if 0.0 < t < 1.0:
            dot = sum(a * b for a, b in zip(f, u, strict=True))
            assert abs(dot) <= 1e-9 * (1.0 + size)


def test_on_the_segment_no_force_and_damping_opposes_the_offset_growing() -> None:
    s, g, p = (0.0, 0.0, 0.5), (0.2, 0.0, 0.5), CorridorParams(k=100.0, f_max=7.0, damping=5.0)
    assert corridor_force(s, g, (0.1, 0.0, 0.5), STILL, p) == (0.0, 0.0, 0.0)
    off = (0.1, 0.01, 0.5)
    still = corridor_force(s, g, off, STILL, p)
    assert still == pytest.approx((0.0, -1.0, 0.0))  # 1 cm off: 1 N back
    away = corridor_force(s, g, off, (0.0, 0.1, 0.0), p)
    along = corridor_force(s, g, off, (0.1, 0.0, 0.0), p)
    assert away[1] == pytest.approx(-1.5) and along == still  # damping along the offset only


def test_the_corridors_potential_is_the_work_of_its_force() -> None:
    """Along a path the field's stored energy grows by minus the work its force does."""
    law = CorridorForce(
        (0.0, 0.0, 0.5), (0.2, 0.1, 0.5), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0), CorridorParams()
    )
    path = [(0.3 * i / 2000, 0.12 * math.sin(i / 300), 0.5 + 0.05 * i / 2000) for i in range(2001)]
    work = 0.0
    for a, b in itertools.pairwise(path):
        mid = tuple(0.5 * (x + y) for x, y in zip(a, b, strict=True))
        f = law.force_at(mid)  # type: ignore[arg-type]
        work += sum(fi * (y - x) for fi, x, y in zip(f, a, b, strict=True))
    stored = law.potential_change(path[0], path[-1])
    assert stored > 0.01  # the path ends off the segment, past the cap's knee
    assert stored == pytest.approx(-work, rel=1e-3)


# the context the tick gives every law ------------------------------------------------------


def test_the_phase_start_is_where_the_tip_was_when_the_goal_jumped() -> None:
    scene = CONFIG.scene
    state = initial(CONFIG, tip=scene.start_tip, paradigm=CORRIDOR)
    assert state.start == scene.start_tip
    tip = scene.item_grasp_point(0)
    state, out = tick(state, TickInput(tip=tip, grasped=True), 0.01, config=CONFIG)
    assert out.phase == "placing" and state.start == tip
    later = (tip[0] + 0.01, tip[1], tip[2])
    state, out = tick(state, TickInput(tip=later, grasped=True), 0.01, config=CONFIG)
    assert state.start == tip  # the phase goes on: the start stays


@given(tips=st.lists(points, min_size=2, max_size=30))
def test_the_corridor_law_at_the_tip_is_the_servers_force(tips: list[Any]) -> None:
    """Its wire form and back, evaluated at the tick's tip: the tick's force, to the bit."""
    state = initial(CONFIG, tip=tips[0], paradigm=CORRIDOR)
    for tip in tips:
        state, out = tick(state, TickInput(tip=tip), 0.01, config=CONFIG)
        law = law_from_dict(
            json.loads(json.dumps(law_dict(law_of(state, out, tip=tip, config=CONFIG))))
        )
        assert law.guidance == "corridor"
        assert law.force_at(tip) == out.force


# the corridor on both engines, in the bridge's renderer, live ------------------------------


def test_the_corridors_batch_kernel_is_its_one_run_code_to_the_bit() -> None:
    rng = np.random.default_rng(7)
    start, goal, tip, vel = (tuple(rng.uniform(-0.3, 0.3, (3, 64))) for _ in range(4))
    k = rng.uniform(0.0, 300.0, 64)
    p = CorridorParams(k=k, f_max=7.0, damping=2.0)  # type: ignore[arg-type]  # (per run)
    got = corridor_force(start, goal, tip, vel, p)  # type: ignore[arg-type]
    for j in range(64):
        s, g, t, v = (
            (float(x[j]), float(y[j]), float(z[j])) for x, y, z in (start, goal, tip, vel)
        )
        one = corridor_force(s, g, t, v, CorridorParams(k=float(k[j]), f_max=7.0, damping=2.0))
        assert one == (got[0][j], got[1][j], got[2][j])


def test_the_corridor_gives_the_same_trial_one_at_a_time_and_in_a_batch(
    compact_scene: Any,
) -> None:
    """Whole trials of the batch engine against the one-run code, as tests/episode/test_batch.py
    checks the built-in paradigms: the same trial, to the bit. The parameters differ per run."""
    config, _, _ = apply(
        ControlConfig(scene=compact_scene.scene), SimParams(), {"corridor.damping": 2.0}
    )
    base = config.laws["corridor"]
    configs = [
        replace(config, laws={**config.laws, "corridor": replace(base, k=k)})
        for k in (60.0, 100.0, 140.0, 200.0)
    ]
    ops, seeds = ["expert", "expert", "naive", "naive"], [0, 1, 1, 2]
    batch = run_batch(
        CORRIDOR, operator=stack([PROFILES[o] for o in ops]), seeds=seeds, config=stack(configs),
        max_time_s=25.0,
    )  # fmt: skip
    for op, seed, cfg, m in zip(ops, seeds, configs, batch, strict=True):
        one = run_trial(CORRIDOR, operator=op, seed=seed, config=cfg, max_time_s=25.0).metrics
        assert one.completed and one == m  # every engine draws the same numbers: to the bit
        assert m.assistance_mean_n > 0.0


def test_the_bridges_renderer_renders_the_corridor() -> None:
    state = initial(CONFIG, tip=(0.0, 0.0, 0.5), paradigm=CORRIDOR)
    state, out = tick(state, TickInput(tip=(0.0, 0.0, 0.5)), 0.01, config=CONFIG)
    state, out = tick(state, TickInput(tip=(0.0, 0.03, 0.52)), 0.01, config=CONFIG)
    assert out.force != (0.0, 0.0, 0.0)
    law = law_from_dict(law_dict(law_of(state, out, tip=(0.0, 0.03, 0.52), config=CONFIG)))
    server = DEFAULT_MAPPINGS["haptic"]
    r = LocalRenderer(mapping=BridgeMapping(mode="position"), server=server, passivity=True)
    r.on_state(law, None)
    first = r.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001)
    assert first.law_force != (0.0, 0.0, 0.0)
    second = r.step((0.001, 0.0, 0.0), (1.0, 0.0, 0.0), 0.001)  # the field's energy is counted
    assert second.force != (0.0, 0.0, 0.0)


def test_the_protocol_takes_any_registered_law() -> None:
    from app.live.protocol import ProtocolError, parse, resolve_paradigm

    msg = parse('{"type": "set_paradigm", "alpha": [0, 0, 1], "guidance": "corridor"}')
    p = resolve_paradigm(msg)  # type: ignore[arg-type]
    assert (p.name, p.guidance, p.label) == ("blended", "corridor", "alpha=0,0,1+corridor")
    with pytest.raises(ProtocolError) as bad:
        parse('{"type": "set_paradigm", "paradigm": "msae", "guidance": "corrido"}')
    assert bad.value.code == "unknown_paradigm" and "corridor" in bad.value.message
    with pytest.raises(ProtocolError) as long:
        parse('{"type": "set_paradigm", "alpha": [0, 0, 1], "guidance": "%s"}' % ("x" * 65))
    assert long.value.code == "invalid"


async def test_live_switching_to_the_corridor(live_server: Any) -> None:
    """A real client against a running server: switch to the corridor, feel it in the renderer."""
    from app.client import ConsoleClient

    async with ConsoleClient(live_server.url, live_server.experimenter_token) as c:
        assert "corridor" in c.welcome["guidance_modes"]
        await c.set_paradigm(alpha=(0.0, 0.0, 0.0), guidance="bogus")
        err = await c.recv_type("error")
        assert err["code"] == "unknown_paradigm" and "corridor" in err["message"]
        await c.set_paradigm(alpha=(0.0, 0.0, 0.0), guidance="corridor")
        await c.wait_state(lambda s: s["guidance"] == "corridor")
        seen = None
        for _ in range(200):  # push the tip off the line from the start to the first cube
            await c.command((0.0, 1.0, 0.0), device="keyboard")
            s = await c.recv_type("state")
            if s["law"]["guidance"] == "corridor" and any(s["force"]):
                seen = s
                break
        assert seen is not None
        law = law_from_dict(seen["law"])
        assert law.force_at(tuple(seen["law"]["anchor"])) == tuple(seen["force"])
        r = LocalRenderer(mapping=BridgeMapping(mode="rate"), server=DEFAULT_MAPPINGS["haptic"])
        r.on_state(law, seen["seq_ack"])
        assert r.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.001).law_force != (0.0, 0.0, 0.0)


def test_a_study_names_each_condition_and_runs_the_corridor_on_both_engines(
    tmp_path: Path,
) -> None:
    study = tmp_path / "two.toml"
    study.write_text(
        'name = "two"\nseed = 3\nreps = 2\noperators = ["naive"]\n'
        'paradigms = [{alpha = [0.5, 0.5, 1.0], guidance = "corridor"},\n'
        '             {alpha = [0.5, 0.5, 1.0], guidance = "none"}]\n'
        'fixed = {max_time_s = 5.0, "corridor.k" = 80.0}\n'
    )
    rows, runs = {}, {}
    for eng in ("pool", "batch"):
        out = tmp_path / eng
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "study", "run", str(study), "--out", str(out),
             "--workers", "1", "--engine", eng],
            capture_output=True, text=True, timeout=600, cwd=tmp_path,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        with (out / "summary.csv").open() as f:
            rows[eng] = sorted(row["paradigm"] for row in csv.DictReader(f))
        with (out / "runs.csv").open() as f:
            runs[eng] = sorted(
                tuple(v for k, v in row.items() if k != "engine") for row in csv.DictReader(f)
            )
    assert rows["pool"] == rows["batch"] == ["alpha=0.5,0.5,1+corridor", "alpha=0.5,0.5,1+none"]
    assert runs["pool"] == runs["batch"]  # one family of streams: the same trials, every metric


# the worked example and a lab's own law ----------------------------------------------------


def test_docs_extending_quotes_the_corridor_file_as_it_is() -> None:
    """Every code block of docs/extending.md that quotes corridor.py is in it, verbatim."""
    doc = (ROOT / "docs/extending.md").read_text()
    source = (ROOT / "app/control/guidance/corridor.py").read_text()
    blocks = re.findall(r"```python\n(.*?)```", doc, re.S)
    quoted = [b for b in blocks if not b.startswith("# ")]  # (a block of another file says so)
    assert len(quoted) >= 5
    for b in quoted:
        assert b in source, b
    assert "register(Corridor())" in (ROOT / "app/control/guidance/__init__.py").read_text()


SPRING = '''
"""A lab's law: a plain spring toward the goal (its own package, found by its entry point)."""
import math
from dataclasses import dataclass

@dataclass(frozen=True)
class SpringParams:
    k: float = 30.0

@dataclass(frozen=True)
class SpringForce:
    goal: tuple
    anchor: tuple
    k: float
    guidance = "spring"

    def force_at(self, p):
        return tuple(self.k * (g - x) for g, x in zip(self.goal, p))

    def potential_change(self, a, b):
        d2 = lambda p: sum((g - x) ** 2 for g, x in zip(self.goal, p))
        return 0.5 * self.k * (d2(b) - d2(a))

    def wire(self):
        return {"guidance": "spring", "goal": list(self.goal), "anchor": list(self.anchor),
                "k": self.k}

class Spring:
    name = key = "spring"

    def defaults(self):
        return SpringParams()

    def start(self):
        return None

    def step(self, state, ctx, params):
        force = tuple(params.k * (g - x) for g, x in zip(ctx.goal, ctx.tip))
        return None, force, params.k

    def in_force(self, state, ctx, params, force):
        return SpringForce(ctx.goal, ctx.tip, params.k)

    def from_wire(self, d):
        return SpringForce(tuple(d["goal"]), tuple(d["anchor"]), float(d["k"]))
'''


def test_a_labs_package_adds_a_law_through_its_entry_point(tmp_path: Path) -> None:
    (tmp_path / "sgm_spring.py").write_text(SPRING)
    info = tmp_path / "sgm_spring-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: sgm-spring\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[sgm.guidance]\nspring = sgm_spring:Spring\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}

    def sgm(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "app.cli", *args],
            capture_output=True, text=True, timeout=120, env=env,
        )  # fmt: skip

    r = sgm("simulate", "--alpha", "0,0,0", "--guidance", "spring", "--param", "spring.k=20",
            "--max-time", "5", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["paradigm"] == "alpha=0,0,0+spring" and out["assistance_mean_n"] > 0.0
    listed = sgm("simulate", "--list-params")
    assert re.search(r"^spring\.k +30\.0$", listed.stdout, re.M)
    (info / "entry_points.txt").write_text("[sgm.guidance]\nspring = sgm_spring:Missing\n")
    bad = sgm("simulate", "--alpha", "0,0,0", "--guidance", "spring", "--json")
    assert bad.returncode == 2
    assert bad.stderr.startswith(
        "sgm: error: entry point spring = 'sgm_spring:Missing' (sgm.guidance)"
    )
