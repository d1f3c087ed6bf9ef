"""The dashboard in real headless Chromium (Playwright) against a real uvicorn server with worker processes.

Opens the app, uploads a recording (progress bar, then its results page), starts a simulated squats
session, watches the angle change and the chart draw, sets the zero pose, sees ROM and repetitions
grow, checks that the viser 3-D view renders the leg (coloured pixels, not a blank canvas), stops the
session and exports it. Screenshots go to ``test-artifacts/``.

Needs Debian's ``/usr/bin/chromium``: without it the tests skip with the reason, and fail under ``CI=true``.
"""

from __future__ import annotations

import contextlib
import faulthandler
import io
import os
import re
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn
from pydantic import SecretStr

from app.core.config import UVICORN_OPTIONS, Settings
from app.main import create_app
from pipeline.recording import write_csv
from tests.app.conftest import small_recording
from tests.e2e.conftest import free_port

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
LAUNCH_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
]

pytestmark = pytest.mark.browser


def _need_chromium() -> None:
    if CHROMIUM.exists():
        return
    reason = f"{CHROMIUM} is missing (apt-get install chromium): browser tests cannot run"
    if os.environ.get("CI") == "true":
        pytest.fail(reason)
    print(f"SKIP: {reason}")
    pytest.skip(reason)


ADMIN_USER, ADMIN_PASSWORD = "admin", "admin-password-for-browser-tests"


@dataclass
class Dashboard:
    base: str
    app: Any  # the FastAPI app the server runs (its state holds the scene manager)
    headers: dict[str, str] = field(default_factory=dict)  # API login (bearer), when the app has logins
    cookies: list[dict[str, Any]] = field(default_factory=list)  # the same login for the browser

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base, timeout=30, headers=self.headers)


def _login(dash: Dashboard) -> None:
    """Sign in as the admin when the app has logins (the page then uses the login cookies)."""
    with httpx.Client(base_url=dash.base, timeout=30) as c:
        r = c.post("/api/auth/login", json={"username": ADMIN_USER, "password": ADMIN_PASSWORD})
    if r.status_code == 404:
        return
    r.raise_for_status()
    dash.headers = {"Authorization": f"Bearer {r.json()['access_token']}"}
    dash.cookies = [
        {"name": k, "value": v, "url": dash.base, "sameSite": "Strict", "httpOnly": k == "knee_session"}
        for k, v in r.cookies.items()
    ]


@contextlib.contextmanager
def _dashboard_server(tmp_path: Path) -> Iterator[Dashboard]:
    port = free_port()
    settings = Settings(
        data_dir=tmp_path / "data",
        default_source="none",
        worker_processes=1,
        frontend_dir=ROOT / "frontend",
        host="127.0.0.1",
        port=port,
        log_level="warning",
    )
    if "admin_password" in Settings.model_fields:
        settings = settings.model_copy(
            update={"admin_user": ADMIN_USER, "admin_password": SecretStr(ADMIN_PASSWORD)}
        )
    app = create_app(settings)
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", **UVICORN_OPTIONS)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        dash = Dashboard(f"http://127.0.0.1:{port}", app)
        _login(dash)
        with dash.client() as c:
            while not all(h["alive"] for h in c.get("/healthz").json()["hosts"]):
                assert time.monotonic() < deadline, "pipeline host did not come up"
                time.sleep(0.1)
        yield dash
    finally:
        server.should_exit = True
        t0 = time.monotonic()
        thread.join(timeout=60)
        print(f"server stopped in {time.monotonic() - t0:.1f} s")
        if thread.is_alive():
            faulthandler.dump_traceback(all_threads=True)  # where it hangs, for the report
            pytest.fail("the server did not stop within 60 s")


@pytest.fixture(scope="module")
def dashboard(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Dashboard]:
    _need_chromium()
    with _dashboard_server(tmp_path_factory.mktemp("dashboard")) as srv:
        yield srv


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    _need_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=LAUNCH_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Any, dashboard: Dashboard, request: pytest.FixtureRequest) -> Iterator[Any]:
    ctx = browser.new_context(
        viewport={"width": 1600, "height": 1000}, base_url=dashboard.base, accept_downloads=True
    )
    if dashboard.cookies:
        ctx.add_cookies(dashboard.cookies)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("console", lambda m: m.type == "error" and errors.append(f"console: {m.text}"))
    try:
        yield pg
    finally:
        ARTIFACTS.mkdir(exist_ok=True)
        with contextlib.suppress(Exception):  # the last state of every test, to look at when it fails
            pg.screenshot(path=str(ARTIFACTS / f"last-{request.node.name}.png"), full_page=True)
        ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def _coloured_pixels(png: bytes) -> tuple[int, int, int]:
    """(bluish, greenish, total) pixel counts of a screenshot: the thigh is blue, the shank green."""
    import matplotlib.image as mpimg

    img = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(np.int16)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = int(np.count_nonzero((b > r + 50) & (b > g + 15)))
    green = int(np.count_nonzero((g > r + 50) & (g > b + 15)))
    return blue, green, r.size


def _number(text: str) -> float | None:
    m = re.search(r"-?\d+(\.\d+)?", text)
    return float(m.group()) if m else None


def _wait_for(cond: Any, timeout: float, what: str, step: float = 0.25) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def test_upload_shows_progress_then_results(page: Any, dashboard: Dashboard, tmp_path: Path) -> None:
    with dashboard.client() as c:
        assert c.post("/api/subjects", json={"code": "P-001", "leg": "left"}).status_code == 201
    csv = tmp_path / "squats.csv"
    with csv.open("w") as f:
        write_csv(small_recording(seconds=30.0, seed=3), f)  # type: ignore[arg-type]
    page.goto("/")
    page.get_by_label("Subject", exact=True).select_option(label="P-001 (left leg)")
    page.get_by_test_id("source-upload").check()
    page.get_by_test_id("file").set_input_files(str(csv))
    page.get_by_test_id("start-session").click()
    page.wait_for_url(re.compile(r"/sessions/\d+$"), timeout=60_000)
    assert page.get_by_test_id("upload-progress").count() == 0  # left the sessions page
    page.wait_for_selector('[data-testid="status"]:text("completed")', timeout=30_000)
    page.wait_for_function("document.body.dataset.mode === 'results'")
    sid = int(page.url.rsplit("/", 1)[1])
    with dashboard.client() as c:
        row = c.get(f"/api/sessions/{sid}").json()
    assert row["n_samples"] == 3001 and row["source_kind"] == "replay"
    assert page.locator("#samples").inner_text() == "3001"
    shown = _number(page.get_by_test_id("rom-range").inner_text())
    want = row["rom_range_deg"]
    assert (shown is None) if want is None else (shown == round(want)), (shown, want)
    assert page.get_by_test_id("reps").inner_text() == str(row["reps"])
    assert page.get_by_test_id("spread").inner_text() == f"{row['axis_spread_deg']:.1f}"
    assert page.get_by_test_id("viser").is_hidden()  # no 3-D server for a finished session
    assert page.get_by_test_id("angle-state").is_hidden()  # a live state only
    _wait_for(lambda: _chart_pixels(page, "#angle-chart") > 200, 10, "the results chart to draw")


def _chart_pixels(page: Any, box: str) -> int:
    """Pixels in the uPlot canvas inside ``box`` drawn in the angle series' blue (25, 90, 160)."""
    return int(
        page.evaluate(
            """(box) => {
              const c = document.querySelector(box + ' canvas');
              if (!c) return 0;
              const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
              let n = 0;
              for (let i = 0; i < d.length; i += 4)
                if (Math.abs(d[i] - 25) < 40 && Math.abs(d[i + 1] - 90) < 40
                    && Math.abs(d[i + 2] - 160) < 40) n++;
              return n;
            }""",
            box,
        )
    )


def test_live_squats_session_end_to_end(page: Any, dashboard: Dashboard) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.goto("/")
    page.wait_for_selector('#subject option:text("P-001 (left leg)")', state="attached")
    page.get_by_label("Subject", exact=True).select_option(label="P-001 (left leg)")
    page.get_by_label("Exercise", exact=True).select_option("squats")
    page.get_by_test_id("source-simulator").check()
    page.get_by_test_id("start-session").click()
    page.wait_for_url(re.compile(r"/sessions/\d+$"), timeout=60_000)
    sid = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector('[data-testid="status"]:text("running")', timeout=30_000)

    angle = page.get_by_test_id("angle")
    first = _wait_for(lambda: _number(angle.inner_text()), 20, "a first angle")
    _wait_for(
        lambda: (a := _number(angle.inner_text())) is not None and abs(a - first) > 5,
        20,
        "the angle to change",
    )
    _wait_for(lambda: _chart_pixels(page, "#angle-chart") > 200, 10, "the live chart to draw")
    # (the rate is measured from the source's sample counter; it is not checked against 100 Hz here
    # because a loaded CI machine can starve the simulator)
    _wait_for(lambda: (_number(page.get_by_test_id("rate").inner_text()) or 0) > 0, 10, "a sample rate")

    straight: list[bool] = []

    def zero_pose_set() -> bool:
        # with the leg straight, as a clinician sets it: the simulator also rests at the bottom of each
        # squat, and a zero taken there (98.6° on one of 120 seeds offline) makes standing read -98°;
        # the flexion sign is then decided again and the range of motion restarts mid-squat. Straight
        # on two polls 0.5 s apart: just up from the bottom, the request would take the still window
        # that ended there less than a second ago (pipeline.zero_pose.select_zero)
        reading = _number(angle.inner_text())
        straight.append(reading is not None and abs(reading) < 10.0)
        if straight[-2:] != [True, True]:
            return False
        page.get_by_test_id("zero-pose").click()
        page.wait_for_function(
            "document.querySelector('#zero-result').textContent.startsWith('Zero pose ') "
            "&& !document.querySelector('[data-testid=zero-pose]').disabled",
            timeout=10_000,
        )
        return page.locator("#zero-result").inner_text().startswith("Zero pose set")

    _wait_for(
        zero_pose_set,
        30,
        "the zero pose to be accepted standing (the simulator stands still between squats)",
        0.5,
    )
    replied = _number(page.locator("#zero-result").inner_text())
    assert replied is not None
    # The bias shown follows the frames, which carry the bias the worker applies now (the pipeline may
    # change it later, e.g. when it settles the flexion sign), so only its presence is checked here.
    bias = _wait_for(lambda: _number(page.get_by_test_id("bias").inner_text()), 5, "the bias on the page")
    print(f"zero pose: reply bias {replied}°, bias in the frames now {bias}°")

    reps0 = int(page.get_by_test_id("reps").inner_text())
    rom0 = _number(page.get_by_test_id("rom-range").inner_text()) or 0.0
    _wait_for(
        lambda: int(page.get_by_test_id("reps").inner_text()) > reps0, 30, "the repetition count to grow"
    )
    rom1 = _number(page.get_by_test_id("rom-range").inner_text())
    assert rom1 is not None and rom1 >= rom0 and rom1 > 20
    # the frames' flags say how far the angle can be trusted: by now the axis has converged
    state = page.get_by_test_id("angle-state")
    _wait_for(lambda: state.inner_text() == "tracking", 20, "the angle state to read tracking")

    # The 3-D view: viser's client in the iframe, same origin through /viser/{id}/, renders the leg.
    frame = page.frame_locator('[data-testid="viser"]')
    frame.locator("canvas").first.wait_for(timeout=30_000)
    viser_el = page.get_by_test_id("viser")
    viser_el.scroll_into_view_if_needed()

    def leg_drawn() -> tuple[int, int, int] | None:
        counts = _coloured_pixels(viser_el.screenshot())
        return counts if counts[0] > 300 and counts[1] > 300 else None

    blue, green, total = _wait_for(leg_drawn, 40, "the viser canvas to draw the thigh and the shank", 1.0)
    print(f"viser view: {blue} blue (thigh) and {green} green (shank) pixels of {total}")
    assert frame.get_by_text("Share").count() == 0  # the share button is hidden
    viser_el.screenshot(path=str(ARTIFACTS / "viser-3d-view.png"))
    page.screenshot(path=str(ARTIFACTS / "live-session.png"), full_page=True)
    live_scene = dashboard.app.state.scenes.get(sid)
    assert live_scene is not None and live_scene.stats()["clients"] >= 1
    u0, c0, t0 = live_scene.updates, live_scene.cpu_s, time.monotonic()
    time.sleep(3.0)
    n, dt = live_scene.updates - u0, time.monotonic() - t0
    per_update_ms = 1000 * (live_scene.cpu_s - c0) / max(n, 1)
    print(f"3-D scene: {n / dt:.1f} updates/s, {per_update_ms:.2f} ms CPU per update")
    # the scene follows the session live (nominally ~25 updates/s, one per angle batch the hub
    # delivers); its rate and cost are benchmarks/viser_scenes.py's to measure, not a shared CI
    # machine's: a loaded run read 20.0/s (60 updates in 3.0002 s) against a bound of 20
    assert n / dt >= 10.0, f"{n / dt:.1f} scene updates/s"
    scene = live_scene.port

    page.get_by_test_id("stop").click()
    page.wait_for_selector('[data-testid="status"]:text("stopped")', timeout=30_000)
    page.wait_for_function("document.body.dataset.mode === 'results'")
    assert viser_el.is_hidden()
    with page.expect_download() as dl:
        page.get_by_test_id("export-csv").click()
    body = Path(dl.value.path()).read_text()
    header, *rows = body.strip().splitlines()
    assert header.startswith("t,") and header.endswith("angle_deg,axis_spread_deg")
    assert len(rows) > 500
    # The scene's viser server is stopped with the session: its port refuses connections.
    _wait_for(lambda: not _port_open(scene), 10, "the viser server to stop")

    page.goto("/")
    page.wait_for_selector(f'tr[data-session-id="{sid}"]')
    page.wait_for_selector(".trend canvas")  # the subject's ROM trend chart
    page.screenshot(path=str(ARTIFACTS / "sessions-page.png"), full_page=True)
    # Delete (after the confirmation dialog) removes the row and the session.
    page.once("dialog", lambda d: d.accept())
    page.get_by_test_id(f"delete-{sid}").click()
    page.wait_for_selector(f'tr[data-session-id="{sid}"]', state="detached")
    with dashboard.client() as c:
        assert c.get(f"/api/sessions/{sid}").status_code == 404


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0
