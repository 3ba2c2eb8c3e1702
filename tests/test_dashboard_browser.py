"""Headless Chromium on the dashboard: enter a token, open a finished study, find the heatmap.

Debian's chromium driven by playwright (``executable_path``; playwright downloads no browser).
The API server and a Celery worker run on PostgreSQL and Redis (tests/api_fixtures.py). The
screenshot is saved in the test's temporary directory.
"""

from __future__ import annotations

import time

import httpx

pytest_plugins = ["api_fixtures"]

STUDY = {
    "name": "browser-study",
    "models": ["simplified", "detailed"],
    "structure": {"T_eq": [0.5, 1.0], "w_s": [18, 300]},
    "suites": {
        "sine": {
            "periods": [0.4, 0.7, 1.0],
            "amplitudes_gal": [50, 200],
            "cycles": 2,
            "ramp_cycles": 1.0,
            "free_vibration_s": 0.5,
        }
    },
}


def test_dashboard_shows_correlation_heatmaps(api_stack, chromium_path, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from playwright.sync_api import sync_playwright

    token = api_stack.token("erin", name="browser")
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=api_stack.base_url, headers=headers, timeout=60) as client:
        r = client.post("/studies", json=STUDY)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        deadline = time.monotonic() + 90
        while client.get(f"/studies/{sid}").json()["status"] in ("queued", "running"):
            assert time.monotonic() < deadline, "study did not finish"
            time.sleep(0.3)
        assert client.get(f"/studies/{sid}").json()["status"] == "done"

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=chromium_path, headless=True, args=["--no-sandbox"]
        )
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 1600})
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            requests: list[str] = []
            page.on("request", lambda req: requests.append(req.url))
            page.goto(api_stack.base_url + "/")
            page.fill("#token-input", token)
            page.click("#token-save")
            row = page.locator(f'tr.study-row[data-study-id="{sid}"]')
            row.wait_for(timeout=15_000)
            assert "100 %" in row.inner_text()
            assert page.inner_text("#token-status") == "token accepted"
            row.click()
            for amp in (50, 200):
                # plotly draws a heatmap trace as an <image> inside g.hm of the heatmap layer
                page.locator(f"#heatmap-{amp} g.hm image").wait_for(timeout=20_000)
            titles = page.locator("#correlation-plots .gtitle").all_text_contents()
            assert titles == ["50 gal", "200 gal"]
            cell_text = page.locator("#heatmap-200 g.hm text, #heatmap-200 .textpoint").count()
            assert cell_text >= 4  # one value label per T_eq x w_s cell
            page.locator("#spectra-plot .scatterlayer .trace").first.wait_for(timeout=10_000)
            assert page.locator("#spectra-plot .scatterlayer .trace").count() == 2
            assert page.locator("#cases-body tr").count() > 0
            assert "done" in page.inner_text("#study-status")
            # a case's time histories (recomputed by the API) and the vehicle's static curves
            page.locator("#cases-body tr").first.click()
            page.locator("#history-plot .scatterlayer .trace").first.wait_for(timeout=20_000)
            assert "points" in page.inner_text("#history-message")
            page.click("#pushover-load")
            page.wait_for_function(
                "document.querySelectorAll('#pushover-plot .scatterlayer .trace').length >= 6",
                timeout=60_000,
            )
            assert "wheel load reaches zero" in page.inner_text("#pushover-message")
            page.screenshot(path=str(tmp_path / "dashboard.png"), full_page=True)
            assert (tmp_path / "dashboard.png").stat().st_size > 10_000
            assert not errors, errors
            outside = [u for u in requests if not u.startswith(api_stack.base_url)]
            assert not outside, f"the dashboard fetched from elsewhere: {outside}"
        finally:
            browser.close()
