"""Remote monitoring through a share link, in real headless Chromium against a real uvicorn server.

The signed-in clinician starts a simulated squats session, creates a read-only share link on the session
page, copies it; a second browser context without any cookie opens the link and watches: the angle
changes, the chart draws, the viser 3-D view renders the leg through the token, and there is no zero
pose, stop, export or share control; a direct export request with the token is refused (403). Then the
clinician revokes the link and the watcher's page says the link ended. Screenshots go to
``test-artifacts/``.

Uses the fixtures of ``test_browser`` (server with a tmp DB, Chromium, the admin's logged-in page): without
``/usr/bin/chromium`` the test skips with the reason, and fails under ``CI=true``.
"""

from __future__ import annotations

import re
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest

from tests.e2e.test_browser import (  # noqa: F401  (browser, dashboard and page are fixtures)
    ARTIFACTS,
    Dashboard,
    _chart_pixels,
    _coloured_pixels,
    _number,
    _wait_for,
    browser,
    dashboard,
    page,
)

pytestmark = pytest.mark.browser


def _canvas_ink(pg: Any, sel: str) -> int:
    """Non-transparent pixels of a 2-D canvas (the particle cloud draws orange dots on it)."""
    return int(
        pg.evaluate(
            """(sel) => {
              const c = document.querySelector(sel);
              const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
              let n = 0;
              for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
              return n;
            }""",
            sel,
        )
    )


def _watcher(chromium: Any, dash: Dashboard) -> tuple[Any, Any, list[str]]:
    """A second browser context without any cookie, and its page's JavaScript errors."""
    ctx = chromium.new_context(viewport={"width": 1600, "height": 1000}, base_url=dash.base)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("console", lambda m: m.type == "error" and errors.append(f"console: {m.text}"))
    return ctx, pg, errors


def test_share_link_watch_only_then_revoked(page: Any, dashboard: Dashboard, browser: Any) -> None:  # noqa: F811
    ARTIFACTS.mkdir(exist_ok=True)
    page.context.grant_permissions(["clipboard-read", "clipboard-write"], origin=dashboard.base)
    page.goto("/")
    page.get_by_label("Exercise", exact=True).select_option("squats")
    page.get_by_test_id("source-simulator").check()
    page.get_by_test_id("start-session").click()
    page.wait_for_url(re.compile(r"/sessions/\d+$"), timeout=60_000)
    sid = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector('[data-testid="status"]:text("running")', timeout=30_000)

    # The clinician's share controls: 2 h by default, a note, create, the full URL, copy.
    share = page.get_by_test_id("share")
    share.wait_for()
    assert page.get_by_label("Expires after").input_value() == "7200"
    page.get_by_label("For (optional)").fill("Dr. Remote")
    page.get_by_role("button", name="Create link").click()
    url_box = page.get_by_test_id("share-url")
    url_box.wait_for()
    url = url_box.input_value()
    parts = urlsplit(url)
    query = parse_qs(parts.query)
    assert f"{parts.scheme}://{parts.netloc}" == dashboard.base and parts.path == "/", url
    assert query["session"] == [str(sid)] and len(query["share"][0]) >= 20, url
    token = query["share"][0]
    page.get_by_role("button", name="Copy").click()
    page.wait_for_selector('[data-testid="share-msg"]:text("Link copied")')
    assert page.evaluate("navigator.clipboard.readText()") == url
    with dashboard.client() as c:
        links = c.get(f"/api/sessions/{sid}/share-links").json()
    assert len(links) == 1 and links[0]["note"] == "Dr. Remote"
    link_id = links[0]["id"]
    row = page.locator(f'#share-rows tr[data-link-id="{link_id}"]')
    assert "Dr. Remote" in row.inner_text()
    revoke = page.get_by_role("button", name=re.compile(r"^Revoke Dr\. Remote, expiring "))
    assert revoke.is_visible()
    share.scroll_into_view_if_needed()
    share.screenshot(path=str(ARTIFACTS / "share-controls.png"))

    # The watcher: no cookies at all, straight to the session page in watch-only mode.
    ctx, watcher, errors = _watcher(browser, dashboard)
    try:
        watcher.goto(url)
        watcher.wait_for_url(re.compile(rf"/sessions/{sid}\?share="), timeout=20_000)
        assert ctx.cookies() == []
        banner = watcher.get_by_test_id("share-banner")
        banner.wait_for()
        assert banner.inner_text().startswith("Watching a shared session (read-only), link expires at ")
        watcher.wait_for_selector('[data-testid="status"]:text("running")', timeout=30_000)
        angle = watcher.get_by_test_id("angle")
        first = _wait_for(lambda: _number(angle.inner_text()), 20, "a first angle on the watcher's page")
        _wait_for(
            lambda: (a := _number(angle.inner_text())) is not None and abs(a - first) > 5,
            20,
            "the angle to change on the watcher's page",
        )
        _wait_for(lambda: _chart_pixels(watcher, "#angle-chart") > 200, 10, "the watcher's chart to draw")
        _wait_for(lambda: (_number(watcher.get_by_test_id("rate").inner_text()) or 0) > 0, 10, "a rate")
        _wait_for(lambda: _number(watcher.get_by_test_id("rom-range").inner_text()) is not None, 10, "ROM")
        _wait_for(lambda: _number(watcher.get_by_test_id("spread").inner_text()) is not None, 10, "spread")
        _wait_for(lambda: _canvas_ink(watcher, "#cloud-j1") > 500, 15, "the particle cloud to draw")
        assert watcher.locator("#connection").inner_text() == "simulated"
        for testid in ("zero-pose", "stop", "start", "export-csv", "export-json", "share", "back"):
            assert watcher.get_by_test_id(testid).is_hidden(), testid
        assert watcher.get_by_role("button", name=re.compile("Zero pose|Stop|Create link")).count() == 0

        # The 3-D view through the token (the iframe's page and its WebSocket).
        viser_el = watcher.get_by_test_id("viser")
        watcher.frame_locator('[data-testid="viser"]').locator("canvas").first.wait_for(timeout=30_000)
        viser_el.scroll_into_view_if_needed()

        def leg_drawn() -> tuple[int, int, int] | None:
            counts = _coloured_pixels(viser_el.screenshot())
            return counts if counts[0] > 300 and counts[1] > 300 else None

        blue, green, total = _wait_for(leg_drawn, 40, "the watcher's viser canvas to draw the leg", 1.0)
        print(f"watcher's viser view: {blue} blue and {green} green pixels of {total}")
        watcher.evaluate("window.scrollTo(0, 0)")
        watcher.screenshot(path=str(ARTIFACTS / "share-watch-only.png"), full_page=True)

        # A direct request with the token, from the watcher's (cookie-less) browser context: refused.
        for r in (
            ctx.request.get(f"/api/sessions/{sid}/export.csv?share={token}"),
            ctx.request.get(f"/api/sessions/{sid}/export.json", headers={"X-Share-Token": token}),
        ):
            assert r.status == 403, (r.url, r.status, r.text())
        assert ctx.request.get(f"/api/sessions/{sid}?share={token}").status == 200  # the token works
        assert not errors, f"JavaScript errors on the watcher's page: {errors}"

        # The clinician revokes the link: the watcher's stream closes (4401) and the page says so.
        revoke.click()
        row.wait_for(state="detached")
        assert page.get_by_test_id("share-msg").inner_text().startswith("Revoked Dr. Remote")
        ended = watcher.get_by_test_id("share-ended")
        ended.wait_for(timeout=20_000)
        assert "share link has ended" in ended.inner_text()
        assert watcher.get_by_test_id("status").inner_text() == "link ended"
        assert viser_el.is_hidden() and banner.is_hidden()
        shown = angle.inner_text()
        watcher.wait_for_timeout(1500)
        assert angle.inner_text() == shown  # nothing live any more
        watcher.screenshot(path=str(ARTIFACTS / "share-link-ended.png"), full_page=True)
        assert not errors, f"JavaScript errors on the watcher's page: {errors}"
        assert ctx.request.get(f"/api/sessions/{sid}?share={token}").status == 401

        # Opening the revoked link later: the page says the link ended, no login page.
        late = ctx.new_page()
        late.goto(url)
        late.get_by_test_id("share-ended").wait_for(timeout=20_000)
        assert "/login.html" not in late.url and late.get_by_test_id("viser").is_hidden()
    finally:
        ctx.close()
    with dashboard.client() as c:
        assert c.post(f"/api/sessions/{sid}/stop").status_code == 200
