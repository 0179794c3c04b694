"""The dashboard in a real browser: Debian's chromium, headless, driven by Debian's chromedriver.

The api is the real one (uvicorn, SQLite file, Zenoh bridge; external learners). The page lists a run
created over REST, draws the learning curves from episode reports that reach the api over Zenoh,
and its buttons change the run's state, checked over REST; a refused action shows the api's reason.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from .conftest import ADMIN_TOKEN, ApiServer, make_run, make_token, wait_until

CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None,
    reason="needs Debian's chromium and chromium-driver packages (`make test` installs them)",
)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)  # with both paths given, selenium-manager never runs
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(argument)
    options.add_argument("--window-size=1400,1200")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    driver.implicitly_wait(0)
    try:
        yield driver
    finally:
        driver.quit()


def _find(driver: Any, css: str, timeout_s: float = 15.0, what: str | None = None) -> Any:
    from selenium.common.exceptions import NoSuchElementException

    def visible() -> Any:
        try:
            element = driver.find_element("css selector", css)
        except NoSuchElementException:
            return None
        return element if element.is_displayed() else None

    return wait_until(visible, timeout_s, what or css, every_s=0.1)


def _click(driver: Any, css: str) -> None:
    """Click, retrying while a refresh replaces the element."""
    from selenium.common.exceptions import StaleElementReferenceException

    for _ in range(20):
        try:
            _find(driver, css).click()
            return
        except StaleElementReferenceException:
            time.sleep(0.05)
    raise AssertionError(f"{css} kept going stale")


def _text(driver: Any, css: str) -> str:
    from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException

    try:
        return str(driver.find_element("css selector", css).text)
    except (NoSuchElementException, StaleElementReferenceException):
        return ""


def _state(admin: httpx.Client, run_id: str) -> dict[str, Any]:
    response = admin.get(f"/api/v1/runs/{run_id}")
    assert response.status_code == 200, response.text
    return dict(response.json())


def _wait_state(
    admin: httpx.Client, browser: Any, run_id: str, state: str, *later: str, suffix: str = ""
) -> None:
    """The run reaches `state` over REST, then the page shows it (with `suffix`), or one of the `later`
    states the run may have moved on to meanwhile (stopping is brief when no actor is online: under
    load the page can first show finished; the events list still has to show the transition)."""
    wait_until(lambda: _state(admin, run_id)["state"] == state, 30, f"the run to be {state} over REST")
    shown = tuple(f"{s}{suffix}" for s in (state, *later))
    wait_until(lambda: _text(browser, "#run-state") in shown, 30, f"the page to show {' or '.join(shown)}")


def _open_with_token(driver: Any, api: ApiServer, token: str) -> None:
    driver.get(f"{api.url}/dashboard")
    driver.execute_script("localStorage.clear()")
    driver.get(f"{api.url}/dashboard")
    field = _find(driver, "#token-input")
    field.clear()
    field.send_keys(token)
    _click(driver, "#token-save")


def _publish_episodes(api: ApiServer, run_id: str, actor_id: str) -> None:
    """Training and evaluation EpisodeReports over Zenoh, as an actor would put them."""
    from steady_shared.protocol.codec import encode
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import EpisodeReport
    from steady_shared.zenoh.session import ZenohSettings, open_session

    keys = Keys(run_id)
    session = open_session(ZenohSettings(connect=(api.zenoh_endpoint,), listen=("tcp/127.0.0.1:0",)))
    try:
        time.sleep(0.5)
        for seq in range(8):
            deterministic = seq % 4 == 3
            report = EpisodeReport(
                run_id=run_id,
                actor_id=actor_id,
                seq=seq,
                policy_version=seq,
                episode=seq,
                steps_total=200 * (seq + 1),
                length=200,
                episode_return=-1500.0 + 150.0 * seq,
                continuity_cost=1.0 / (seq + 1),
                deterministic=deterministic,
                achieved_hz=50.0,
                jitter_p99_ms=0.4,
                dropped_batches=0,
            )
            session.put(keys.episodes(actor_id), encode(report))
        time.sleep(0.5)
    finally:
        session.close()


def test_page_and_assets_are_served_without_a_token(api: ApiServer) -> None:
    page = httpx.get(f"{api.url}/dashboard")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert "default-src 'none'" in page.headers["content-security-policy"]
    assert "<canvas" in page.text
    for asset, kind in (
        ("app.js", "text/javascript"),
        ("charts.js", "text/javascript"),
        ("style.css", "text/css"),
    ):
        response = httpx.get(f"{api.url}/dashboard/{asset}")
        assert response.status_code == 200, asset
        assert response.headers["content-type"].startswith(kind)
    assert httpx.get(f"{api.url}/dashboard/index.html.bak").status_code == 404
    assert httpx.get(f"{api.url}/dashboard/..%2Fdashboard.py").status_code == 404
    assert httpx.get(f"{api.url}/api/v1/runs").status_code == 401  # the data is not


@needs_chromium
def test_a_wrong_token_is_reported(api: ApiServer, browser: Any) -> None:
    _open_with_token(browser, api, "not-a-valid-token")
    banner = _find(browser, "#error", what="the error banner")
    wait_until(lambda: "401" in banner.text, 30, "a 401 in the error banner")
    assert "The api refused the token" in banner.text
    assert "Paste a valid token" in banner.text
    assert _text(browser, "#connection") == "error 401"


@needs_chromium
def test_runs_curves_and_buttons(api: ApiServer, admin: httpx.Client, browser: Any) -> None:
    run = make_run(admin, name="dashboard-run", workers=2, total_timesteps=5000)
    other = make_run(admin, name="dashboard-other")
    run_id = run["id"]
    _open_with_token(browser, api, ADMIN_TOKEN)

    # the list shows both runs created over REST
    row = f'#runs-body tr[data-run-id="{run_id}"]'
    _find(browser, row, what="the run's row")
    _find(browser, f'#runs-body tr[data-run-id="{other["id"]}"]')
    assert "dashboard-run" in _text(browser, row)
    assert "created" in _text(browser, f"{row} .state")
    assert "0 / 5000" in _text(browser, row)
    assert browser.execute_script("return localStorage.getItem('steady.token')") == ADMIN_TOKEN

    _click(browser, row)
    wait_until(lambda: _text(browser, "#run-title") == "dashboard-run", 30, "the run panel")
    assert _find(browser, '#controls button[data-action="pause"]').get_attribute("disabled") is not None

    # a refused action: the api's 409 and its reason are shown, nothing changes
    _click(browser, '#controls button[data-action="estop"]')
    banner = _find(browser, "#error", what="the error banner")
    wait_until(lambda: "409" in banner.text, 30, "the 409 in the error banner")
    assert f"cannot estop run {run_id} in state created" in banner.text
    assert "allowed in state created: start, stop" in banner.text
    assert _state(admin, run_id)["state"] == "created"

    # Start: the run is running over REST, and the page says so
    _click(browser, '#controls button[data-action="start"]')
    _wait_state(admin, browser, run_id, "running")
    assert not browser.find_element("css selector", "#error").is_displayed()  # a success clears it

    # live curves and workers from episode reports that reach the api over Zenoh
    register = admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": "arm-0"})
    assert register.status_code == 200, register.text
    _publish_episodes(api, run_id, "arm-0")

    def points(chart: str) -> int:
        return int(browser.execute_script(f"return document.getElementById('{chart}').dataset.points || '0'"))

    wait_until(lambda: points("chart-return") == 8, 40, "8 points on the return chart (6 train + 2 eval)")
    assert points("chart-continuity") == 8
    wait_until(lambda: "arm-0" in _text(browser, "#workers-body"), 30, "the worker row")
    assert "online" in _text(browser, '#workers-body tr[data-slot="0"]')
    wait_until(lambda: "eval episode: arm-0 #7" in _text(browser, "#events"), 30, "the episode events")

    # Pause, Resume, then the emergency stop, each checked over REST
    # an e-stopped run says so on the page, also once finished (issue 16: it read as "finished")
    for action, state in (("pause", "paused"), ("resume", "running"), ("estop", "stopping")):
        _click(browser, f'#controls button[data-action="{action}"]')
        later, suffix = (("finished",), " (emergency stop)") if action == "estop" else ((), "")
        _wait_state(admin, browser, run_id, state, *later, suffix=suffix)
    assert _state(admin, run_id)["estopped"] is True
    wait_until(lambda: "state: running \u2192 stopping" in _text(browser, "#events"), 30, "the estop event")
    assert _state(admin, other["id"])["state"] == "created"

    # nothing was loaded from anywhere but the api, and no script failed
    origins = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => new URL(e.name).origin)"
    )
    assert set(origins) <= {api.url}
    severe = [
        entry["message"]
        for entry in browser.get_log("browser")
        if entry["level"] == "SEVERE" and "the server responded with a status of" not in entry["message"]
    ]
    assert severe == []


@needs_chromium
def test_state_filter(api: ApiServer, admin: httpx.Client, browser: Any) -> None:
    running = make_run(admin, name="filter-running")
    assert admin.post(f"/api/v1/runs/{running['id']}/start").status_code == 200
    created = make_run(admin, name="filter-created")
    _open_with_token(browser, api, ADMIN_TOKEN)
    _find(browser, f'#runs-body tr[data-run-id="{created["id"]}"]')
    from selenium.webdriver.support.ui import Select

    Select(_find(browser, "#state-filter")).select_by_visible_text("running")

    def shown() -> set[str]:
        script = "return [...document.querySelectorAll('#runs-body tr')].map(row => row.dataset.runId)"
        return set(browser.execute_script(script))

    wait_until(lambda: running["id"] in shown() and created["id"] not in shown(), 30, "only running runs")
    assert all(admin.get(f"/api/v1/runs/{r}").json()["state"] == "running" for r in shown())


@needs_chromium
def test_a_ppo_runs_rollouts_and_last_update(api: ApiServer, admin: httpx.Client, browser: Any) -> None:
    """A PPO run: the workers table gains the rollout columns the learner's per-worker counters fill,
    and the last update's metrics and round counters are listed; a SAC run shows neither."""
    from .conftest import ZenohPeer

    sac = make_run(admin, name="dashboard-sac")
    run_id = make_run(admin, name="dashboard-ppo", algorithm="ppo", workers=2, hyperparams={})["id"]
    assert admin.post(f"/api/v1/runs/{run_id}/start").status_code == 200
    for name in ("arm-a", "arm-b"):
        admin.post(f"/api/v1/runs/{run_id}/workers/register", json={"actor_id": name}).raise_for_status()
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.5)
        peer.status(
            2048,
            counters={
                "rollout/rounds": 1,
                "rollout/stragglers": 1,
                "worker/arm-a/fragments": 1,
                "worker/arm-a/stragglers": 0,
                "worker/arm-a/stale": 0,
                "worker/arm-b/fragments": 0,
                "worker/arm-b/stragglers": 1,
                "worker/arm-b/stale": 2048,
            },
            metrics={
                "train/approx_kl": 0.015,
                "train/clip_fraction": 0.125,
                "rollout/last_round_wait_s": 0.5,
            },
        )
        peer.episode("arm-a", policy_version=1, episode_return=-812.5, continuity_cost=0.375)
        wait_until(
            lambda: admin.get(f"/api/v1/runs/{run_id}/workers").json()[1]["stale"] == 2048, 20, "the counters"
        )
    finally:
        peer.close()

    _open_with_token(browser, api, ADMIN_TOKEN)
    _click(browser, f'#runs-body tr[data-run-id="{run_id}"]')
    row = '#workers-body tr[data-slot="1"]'
    wait_until(lambda: "arm-b" in _text(browser, row), 30, "the second worker's row")
    header = _text(browser, "#workers-table thead")
    assert "rollouts" in header and "stragglers" in header and "stale" in header
    assert _text(browser, row).split()[-5:-2] == ["0", "1", "2048"]  # rollouts, stragglers, stale
    wait_until(lambda: "-812.5" in _text(browser, '#workers-body tr[data-slot="0"]'), 30, "the last return")
    facts = _text(browser, "#update-facts")
    for name, value in (
        ("train/approx_kl", "0.015"),
        ("rollout/stragglers", "1"),
        ("train/clip_fraction", "0.125"),
    ):
        assert f"{name}\n{value}" in facts or f"{name} {value}" in facts, facts

    _click(browser, f'#runs-body tr[data-run-id="{sac["id"]}"]')
    wait_until(lambda: _text(browser, "#run-title") == "dashboard-sac", 30, "the SAC run's panel")
    wait_until(lambda: "rollouts" not in _text(browser, "#workers-table thead"), 30, "no rollout columns")
    assert not browser.find_element("css selector", "#update-facts").is_displayed()


@needs_chromium
def test_a_robots_refusal_shows_on_its_worker_row(api: ApiServer, admin: httpx.Client, browser: Any) -> None:
    run = make_run(admin, name="dashboard-refusal", workers=2)
    assert admin.post(f"/api/v1/runs/{run['id']}/start").status_code == 200
    token = make_token(admin, "robot", run["id"], name="dash-robot")
    with api.client(token) as robot:
        assert robot.post(f"/api/v1/runs/{run['id']}/workers/register", json={}).status_code == 200
        reason = "this robot refuses the assignment: env factory 'x:y' is not on this robot's allow-list"
        body = {"actor_id": "worker-0", "reason": reason}
        assert robot.post(f"/api/v1/runs/{run['id']}/workers/refusal", json=body).status_code == 200
    _open_with_token(browser, api, ADMIN_TOKEN)
    _click(browser, f'#runs-body tr[data-run-id="{run["id"]}"]')
    row = '#workers-body tr[data-slot="0"]'
    wait_until(lambda: "refused: this robot refuses" in _text(browser, row), 30, "the refusal on the row")


def test_the_api_docs_load_nothing_from_a_cdn(api: ApiServer) -> None:
    """Issue 16: /docs was a blank page offline (Swagger UI from a CDN). Its assets are the api's own."""
    for page, asset in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
        html = httpx.get(api.url + page, timeout=10).text
        assert f"/docs-assets/{asset}" in html and "cdn." not in html and "fonts.googleapis" not in html, page
        served = httpx.get(f"{api.url}/docs-assets/{asset}", timeout=10)
        assert served.status_code == 200 and len(served.content) > 100_000, asset


@needs_chromium
def test_the_docs_page_renders_offline(api: ApiServer, browser: Any) -> None:
    browser.get(f"{api.url}/docs")
    title = _find(browser, ".swagger-ui .info .title", timeout_s=30, what="Swagger UI's title")
    assert "Steady api" in title.text
    _find(browser, ".swagger-ui .opblock", timeout_s=30, what="the operations")
    origins = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => new URL(e.name).origin)"
    )
    assert set(origins) <= {api.url}
