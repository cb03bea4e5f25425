"""The studies API on a real uvicorn server: list, report and plot of a finished study."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from ports import free_port

from app.api.deps import get_studies_dir
from app.api.routes.studies import router
from app.cli import main
from app.config import Settings

STUDY = """
name = "route-study"
paradigms = ["mostly-autonomous", "assist-as-needed"]
operators = ["expert"]
reps = 1
fixed = { max_time_s = 5.0 }
"""


TOKEN = "e-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    root = tmp_path_factory.mktemp("studies")
    f = root.parent / "s.toml"
    f.write_text(STUDY)
    assert (
        main(
            [
                "study",
                "run",
                str(f),
                "--out",
                str(root / "route-study"),
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    app = FastAPI()
    app.include_router(router)
    app.dependency_overrides[get_studies_dir] = lambda: root
    app.state.settings = Settings(experimenter_token=TOKEN, operator_token="o-token")
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    while not srv.started:
        time.sleep(0.01)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(timeout=10)


def test_list_report_and_plot(server: str) -> None:
    with httpx.Client(base_url=server, headers=AUTH) as c:
        studies = c.get("/api/studies").json()
        assert [s["name"] for s in studies] == ["route-study"]
        assert "execution-time" in studies[0]["plots"]
        r = c.get("/api/studies/route-study/report.md")
        assert r.status_code == 200 and r.text.startswith("# Study `route-study`")
        png = c.get("/api/studies/route-study/execution-time.png")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "path",
    [
        "/api/studies/nope/report.md",
        "/api/studies/route-study/nope.png",
        "/api/studies/..%2F..%2Fetc/report.md",
        "/api/studies/route-study/..%2Freport.png",
    ],
)
def test_missing_or_escaping_paths_are_404(server: str, path: str) -> None:
    assert httpx.get(server + path, headers=AUTH).status_code == 404


@pytest.mark.parametrize("path", ["/api/studies", "/api/studies/route-study/report.md"])
def test_every_read_needs_the_experimenter_token(server: str, path: str) -> None:
    assert httpx.get(server + path).status_code == 401
    assert httpx.get(server + path, headers={"Authorization": "Bearer o-token"}).status_code == 403


def test_folder_without_report_is_not_listed(tmp_path: Path) -> None:
    from app.experiments.reports import list_studies

    (tmp_path / "half").mkdir()
    assert list_studies(tmp_path) == []


def test_a_power_study_is_listed_with_its_plot(tmp_path: Path) -> None:
    """A power study has no report.md: its result is power.json and power.png."""
    from app.experiments.reports import list_studies

    folder = tmp_path / "power-abc123"
    folder.mkdir()
    (folder / "power.json").write_text("{}")
    (folder / "power.png").write_bytes(b"")
    (info,) = list_studies(tmp_path)
    assert (info.name, info.plots, info.has_report) == ("power-abc123", ["power"], False)
    assert info.finished is not None
