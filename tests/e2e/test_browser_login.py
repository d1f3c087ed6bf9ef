"""The login page in real headless Chromium against a real uvicorn server (no cookies to start with).

A protected page opened while logged out sends the browser to the login page (with ``?next=``); a wrong
password shows the error and stays there; the right password lands on the page asked for; the header's
"Log out" ends the login (both cookies gone) and returns to the login page, after which the dashboard
sends the browser to the login page again. Screenshots go to ``test-artifacts/``.

Uses the fixtures of ``test_browser`` (server with a tmp DB, Chromium): without ``/usr/bin/chromium``
the test skips with the reason, and fails under ``CI=true``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any
from urllib.parse import quote

import pytest

from tests.e2e.test_browser import (  # noqa: F401  (browser and dashboard are fixtures)
    ADMIN_PASSWORD,
    ADMIN_USER,
    ARTIFACTS,
    Dashboard,
    browser,
    dashboard,
)

pytestmark = pytest.mark.browser


@pytest.fixture
def anon_page(browser: Any, dashboard: Dashboard, request: pytest.FixtureRequest) -> Iterator[Any]:  # noqa: F811
    """A page in a fresh browser context: no login cookies. JavaScript errors fail the test (the
    browser's own "Failed to load resource" lines for the expected 401 answers do not)."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900}, base_url=dashboard.base)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on(
        "console",
        lambda m: (
            m.type == "error"
            and not m.text.startswith("Failed to load resource")
            and errors.append(f"console: {m.text}")
        ),
    )
    try:
        yield pg
    finally:
        ARTIFACTS.mkdir(exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / f"last-{request.node.name}.png"), full_page=True)
        ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def _log_in(pg: Any, password: str) -> None:
    pg.fill("#username", ADMIN_USER)
    pg.fill("#password", password)
    pg.click("[data-testid=login-submit]")


def test_login_logout_and_protected_pages(anon_page: Any, dashboard: Dashboard) -> None:  # noqa: F811
    pg = anon_page
    with dashboard.client() as c:
        r = c.post("/api/sessions", json={"exercise": "squats", "source": {"kind": "simulator"}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]

    # A protected page while logged out: to the login page, remembering where we wanted to go.
    pg.goto(f"/sessions/{sid}")
    pg.wait_for_url(re.compile(r"/login\.html\?next="), timeout=30_000)
    assert pg.url.endswith(f"/login.html?next={quote(f'/sessions/{sid}', safe='')}"), pg.url
    assert pg.title() == "KneeTrack · log in"

    # Wrong password: the error is shown, and we stay on the login page without a login cookie.
    _log_in(pg, "not-the-password")
    error = pg.locator("#error")
    error.filter(has_text="Wrong username or password.").wait_for(timeout=30_000)
    assert "/login.html" in pg.url
    assert not [k for k in pg.context.cookies() if k["name"] == "knee_session"]
    pg.screenshot(path=str(ARTIFACTS / "login-wrong-password.png"))

    # Right password: back to the page we asked for, signed in.
    _log_in(pg, ADMIN_PASSWORD)
    pg.wait_for_url(re.compile(rf"/sessions/{sid}$"), timeout=30_000)
    pg.locator("#title").filter(has_text=f"Session #{sid}").wait_for(timeout=30_000)
    assert [k for k in pg.context.cookies() if k["name"] == "knee_session"]

    # The dashboard after login shows the sessions list and the same login.
    pg.goto("/")
    pg.locator("#list-status").filter(has_text="session(s)").wait_for(timeout=30_000)
    assert pg.url.rstrip("/") == dashboard.base

    # Log out: back on the login page, both cookies gone ...
    pg.click("[data-testid=logout]")
    pg.wait_for_url(re.compile(r"/login\.html$"), timeout=30_000)
    names = {k["name"] for k in pg.context.cookies()}
    assert "knee_session" not in names and "knee_csrf" not in names, names

    # ... and the protected pages send us to the login page again.
    pg.goto("/")
    pg.wait_for_url(re.compile(r"/login\.html\?next=%2F$"), timeout=30_000)
    pg.goto(f"/sessions/{sid}")
    pg.wait_for_url(re.compile(r"/login\.html\?next=%2Fsessions"), timeout=30_000)
