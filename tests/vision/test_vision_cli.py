"""``sgm vision`` CLI: render a simulated set, locate from the files, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.core.scene import load_scene
from app.vision.cli import main


@pytest.fixture(scope="module")
def simset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("simset")
    assert main(["vision", "render-sim", str(out), "--seed", "5"]) == 0
    return out


def _cam(d: Path, k: int, *, depth: bool = True) -> list[str]:
    args = ["--camera", str(d / f"cam_{k}.json"), str(d / f"cam_{k}.png")]
    return [*args, "--depth", str(d / f"cam_{k}_depth.png")] if depth else args


def test_render_sim_writes_a_usable_set(simset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    names = sorted(p.name for p in simset.iterdir())
    assert names == sorted(
        [f"cam_{k}{s}" for k in range(1, 5) for s in (".json", ".png", "_depth.png")]
        + ["scene.json"]
    )


def test_locate_json_matches_the_truth(simset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "vision",
        "locate",
        *_cam(simset, 1),
        *_cam(simset, 2, depth=False),
        *_cam(simset, 3),
        "--json",
    ]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    scene = load_scene(simset / "scene.json")
    truth = {o.name: (*o.xy, scene.table_z - scene.cube_size) for o in scene.items}
    truth.update({o.name: (*o.xy, scene.table_z) for o in scene.targets})
    err = {k: (np.asarray(v) - truth[k]) * 1000 for k, v in data["objects"].items()}
    assert set(err) == set(truth) and data["missing"] == []
    assert all(np.hypot(e[0], e[1]) < 3 and abs(e[2]) < 5 for e in err.values()), err
    assert len(data["cameras"]) == 3
    assert all(c["reprojection_error_px"] < 0.2 for c in data["cameras"])
    assert all(d["z_from_depth"] for d in data["details"].values())


def test_locate_table_output(simset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["vision", "locate", *_cam(simset, 4, depth=False)]) == 0
    out = capsys.readouterr().out
    assert "item_1" in out and "target_2" in out and "missing: none" in out
    assert "reprojection" in out


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


def test_garbage_image_exits_2(
    simset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"definitely not a png")
    assert main(["vision", "locate", "--camera", str(simset / "cam_1.json"), str(junk)]) == 2
    assert "cannot decode image" in _one_line_error(capsys)
    assert (
        main(["vision", "locate", "--camera", str(simset / "cam_1.json"), str(tmp_path / "no.png")])
        == 2
    )
    assert "cannot read image" in _one_line_error(capsys)


def test_malformed_camera_file_exits_2_naming_the_field(
    simset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = json.loads((simset / "cam_1.json").read_text())
    data["intrinsics"]["fy"] = "wide"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["vision", "locate", "--camera", str(bad), str(simset / "cam_1.png")]) == 2
    assert "field 'intrinsics.fy'" in _one_line_error(capsys)


def test_board_not_found_exits_2(
    simset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    img = cv2.imread(str(simset / "cam_1.png"))
    img[150:600, 350:950] = 160  # a sheet over the board
    covered = tmp_path / "covered.png"
    cv2.imwrite(str(covered), img)
    assert main(["vision", "locate", "--camera", str(simset / "cam_1.json"), str(covered)]) == 2
    err = _one_line_error(capsys)
    assert "chessboard 9x6 not found in image" in err and "covered.png" in err


def test_depth_must_follow_a_camera(simset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "vision",
        "locate",
        "--depth",
        str(simset / "cam_1_depth.png"),
        *_cam(simset, 1, depth=False),
    ]
    assert main(argv) == 2
    assert "--depth must come after" in capsys.readouterr().err
    assert (
        main(["vision", "locate", *_cam(simset, 1), "--depth", str(simset / "cam_1_depth.png")])
        == 2
    )
    assert "two --depth" in capsys.readouterr().err


def test_accuracy_sim_reports(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["vision", "accuracy-sim", "--layouts", "1"]) == 0
    out = capsys.readouterr().out
    assert "xy error: max" in out and "objects missing: 0" in out
    assert "red objects" in out and "confident but over the target: 0" in out
    assert main(["vision", "accuracy-sim", "--layouts", "0"]) == 2


def test_render_sim_bad_scene_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "scene.json"
    bad.write_text('{"cube_size": -1}')
    assert main(["vision", "render-sim", str(tmp_path / "out"), "--scene", str(bad)]) == 2
    assert "cube_size" in _one_line_error(capsys)
