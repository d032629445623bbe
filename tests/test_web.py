"""The live web map (issue 18): its state document, its server over real loopback HTTP, and the page in a real browser.

One demo (the built-in SITL and a real daemon, in-process) runs for the whole
module with the map served with controls on; the tests read it over HTTP as
any other tool would.  The pure parts (footprint, ellipses, the token rules)
are tested on their own.
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import threading
import time
import urllib.error
import urllib.request
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs_planner.app.cli import main
from gcs_planner.app.demo import run_demo
from gcs_planner.app.web_map import WebMap, open_web_map, start_web_map
from gcs_planner.config.loader import load_config, load_scenario
from gcs_planner.errors import WebError
from gcs_planner.model import Camera
from gcs_planner.planning.pipeline import build_plan
from gcs_planner.web.server import WebAddress, WebServer, parse_address, read_token
from gcs_planner.web.state import StateHub, StatePublisher, camera_footprint, predicted_visible, track_ellipses

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"
TOKEN = "test-token-0123456789"


# ---------------------------------------------------------------------------- HTTP helpers


def _request(url: str, *, token: str | None = None, body: Any = None, timeout_s: float = 10.0) -> tuple[int, Any]:
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET")
    if token is not None:
        req.add_header("Authorization", f"Bearer {token}")
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as r:
            raw, status, kind = r.read(), r.status, r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as exc:
        raw, status, kind = exc.read(), exc.code, exc.headers.get("Content-Type", "")
    return status, json.loads(raw, parse_constant=_no_constant) if "json" in kind else raw


def _no_constant(name: str) -> None:
    raise AssertionError(f"{name} in a JSON document: not strict JSON")


def _wait(pred: Any, timeout_s: float, what: str) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


# ---------------------------------------------------------------------------- the demo, served


class _Served:
    def __init__(self) -> None:
        self.web: WebMap | None = None
        self.predicted_hub = StateHub()  # the same daemon published as --connect publishes it: the plan's predicted F
        self.predicted: StatePublisher | None = None
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.error: BaseException | None = None

    @property
    def base(self) -> str:
        assert self.web is not None and self.web.server.bound is not None
        return f"http://127.0.0.1:{self.web.server.bound.port}"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The paper's demo (three aircraft) with the web map on 127.0.0.1:0, controls on, token TOKEN."""
    config = load_config(PAPER, require_vehicles=True)
    token_file = tmp_path_factory.mktemp("web") / "token"
    token_file.write_text(TOKEN + "\n")
    s = _Served()

    def on_daemon(daemon: Any) -> Any:
        s.web = start_web_map(daemon, address="127.0.0.1:0", token_file=str(token_file), control=True, source="demo")
        s.predicted = StatePublisher(daemon, s.predicted_hub, source="daemon")
        s.ready.set()
        publish, predicted = s.web.publisher, s.predicted

        def step() -> None:
            publish()
            predicted()

        return step

    def progress(p: Any) -> None:
        if s.web is not None:
            s.web.publisher.add_visible(p.sim_s, p.visible_now)

    def run() -> None:
        try:
            run_demo(config.scenario, config.runtime, minutes=30.0, speedup=10.0, out_dir=tmp_path_factory.mktemp("demo"),
                     should_stop=s.stop.is_set, on_progress=progress, on_daemon=on_daemon)
        except BaseException as exc:  # noqa: BLE001 - reported by the tests
            s.error = exc
            s.ready.set()

    thread = threading.Thread(target=run, name="demo", daemon=True)
    thread.start()
    assert s.ready.wait(60.0), "the demo did not start"
    assert s.error is None, s.error
    # three aircraft on the circles of a plan made with tracks before the tests look
    _wait(lambda: (lambda d: len(d["vehicles"]) == 3 and d["circles"] and d["groups"] and d["tracks"]
                   and all(v["position_m"] for v in d["vehicles"]))(_request(s.base + "/api/state", token=TOKEN)[1]),
          60.0, "three aircraft and a plan with tracks")
    yield s
    s.stop.set()
    thread.join(60.0)
    assert s.web is not None
    s.web.stop()


def test_the_state_document_has_its_keys_and_is_strict_json(served: _Served) -> None:
    status, doc = _request(served.base + "/api/state", token=TOKEN)
    assert status == 200
    assert {"format_version", "seq", "source", "time_s", "plan", "paused", "layout", "vehicles", "tracks",
            "excluded_tracks", "groups", "circles", "warnings", "separation_warnings", "visible"} <= set(doc)
    assert doc["source"] == "demo" and doc["paused"] is False
    assert sorted(v["sysid"] for v in doc["vehicles"]) == [1, 2, 3]
    for v in doc["vehicles"]:
        assert {"sysid", "flavour", "mode", "armed", "lost", "position_m", "alt_m", "course_rad", "heading_deg", "trail_m",
                "group", "circle", "transition_m", "last_upload", "control", "control_note", "camera_footprint_m"} <= set(v)
        assert v["control"] in ("planner", "operator")
        assert len(v["position_m"]) == 2 and v["alt_m"] > 10.0
        assert len(v["camera_footprint_m"]) >= 8  # airborne: the cone meets the ground
        assert 0.0 <= v["heading_deg"] < 360.0
    for c in doc["circles"]:
        assert c["radius_m"] > 0 and c["direction"] in ("cw", "ccw") and len(c["center_m"]) == 2
    assert doc["tracks"], "the demo's GMTI feed gives tracks"
    for t in doc["tracks"]:
        assert t["state"] in ("confirmed", "coasting") and t["sigma_m"] >= 0
        a, b, _ = t["ellipse_m"]
        assert a >= b >= 0
    member_ids = {tid for g in doc["groups"] for tid in g["track_ids"]}
    assert member_ids, "a plan with targets has groups"
    assert doc["visible"]["kind"] == "ground_truth"
    status, scene = _request(served.base + "/api/scene", token=TOKEN)
    assert status == 200 and scene["control"] is True
    assert len(scene["buildings"]) > 10 and scene["origin"]["lat_deg"] == pytest.approx(55.8721)


def test_the_daemons_chart_is_the_plans_predicted_visible_fraction(served: _Served) -> None:
    def settled() -> dict | None:
        d = json.loads(served.predicted_hub.latest()[1] or b"null")
        if not d or len(d["visible"]["history"]) < 3 or not d["circles"]:
            return None
        n = sum(c["targets"] for c in d["circles"])
        f = sum(c["visibility"] * c["targets"] for c in d["circles"] if c["vehicles"]) / n if n else None
        return d if f is not None and d["visible"]["now"] == pytest.approx(f, abs=1e-4) else None

    doc = _wait(settled, 15.0, "the predicted F of the current plan")  # (a plan newer than its first point waits a second)
    assert doc["source"] == "daemon" and doc["visible"]["kind"] == "predicted"
    t = [p[0] for p in doc["visible"]["history"]]
    assert all(b - a >= 0.9 for a, b in zip(t, t[1:]))  # one point a daemon second (the document rounds to 0.1 s)
    assert all(p[1] is None or 0.0 <= p[1] <= 1.0 for p in doc["visible"]["history"])  # None: a plan without targets


def test_every_api_route_needs_the_token_but_the_page_does_not(served: _Served) -> None:
    for path in ("/api/state", "/api/scene", "/api/events"):
        assert _request(served.base + path)[0] == 401
        assert _request(served.base + path, token="wrong")[0] == 401
        assert _request(served.base + path + "?token=wrong")[0] == 401
    assert _request(served.base + "/api/state?token=" + TOKEN)[0] == 200
    assert _request(served.base + "/api/control", body={"action": "pause"})[0] == 401
    status, page = _request(served.base + "/")
    assert status == 200 and b"/static/app.js" in page and b"http" not in page.replace(b"http-equiv", b"")
    for name in ("app.js", "style.css"):
        assert _request(served.base + "/static/" + name)[0] == 200
    assert _request(served.base + "/static/nothing.js")[0] == 404


def test_a_control_request_is_carried_out_on_the_daemons_loop(served: _Served) -> None:
    url = served.base + "/api/control"
    status, answer = _request(url, token=TOKEN, body={"action": "set_aside", "sysid": 2})
    assert status == 200 and answer["ok"] is True and "sys 2 set aside" in answer["message"]

    def row(doc: dict) -> dict:
        return next(v for v in doc["vehicles"] if v["sysid"] == 2)

    doc = _wait(lambda: (lambda d: d if row(d)["control"] == "operator" else None)(
        _request(served.base + "/api/state", token=TOKEN)[1]), 3.0, "sys 2 shown as operator")
    assert "web 127.0.0.1:" in row(doc)["control_note"]
    status, answer = _request(url, token=TOKEN, body={"action": "release", "sysid": 2})
    assert status == 200 and "released" in answer["message"]
    status, answer = _request(url, token=TOKEN, body={"action": "set_aside", "sysid": 99})
    assert status == 400 and answer["ok"] is False and answer["message"].startswith("sysid: no aircraft sys 99")
    status, answer = _request(url, token=TOKEN, body={"action": "fly"})
    assert status == 400 and answer["message"].startswith("action:")
    assert _request(url, token=TOKEN, body=b"{not json")[0] == 400
    _wait(lambda: row(_request(served.base + "/api/state", token=TOKEN)[1])["control"] == "planner", 3.0, "sys 2 released")


def test_server_sent_events_come_at_most_twice_a_second(served: _Served) -> None:
    req = urllib.request.Request(served.base + "/api/events?token=" + TOKEN)
    times: list[float] = []
    plans: list[int] = []
    with urllib.request.urlopen(req, timeout=10.0) as r:
        assert r.headers["Content-Type"].startswith("text/event-stream")
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            line = r.readline()
            if line.startswith(b"data: "):
                times.append(time.monotonic())
                plans.append(json.loads(line[6:])["plan"])
    assert len(times) >= 3, "a live demo publishes about twice a second"
    gaps = np.diff(times)
    assert gaps.min() >= 0.4, gaps  # at most 2 Hz (0.5 s apart, less the reading's jitter)
    assert len(times) <= 6


def test_controls_are_refused_without_web_control_and_a_token_is_required_off_loopback(tmp_path: Path) -> None:
    hub = StateHub()
    hub.set_scene({"name": "x"})
    hub.publish({"plan": 0})
    server = WebServer(hub, WebAddress(host="127.0.0.1", port=0))
    bound = server.start()
    try:
        base = f"http://127.0.0.1:{bound.port}"
        assert _request(base + "/api/state") == (200, {"plan": 0})  # loopback, read-only: no token
        status, answer = _request(base + "/api/control", body={"action": "pause"})
        assert status == 403 and "--web-control" in answer["message"]
        stream = urllib.request.urlopen(base + "/api/events", timeout=5.0)
        assert stream.readline() == b"retry: 1000\n"
        t0 = time.monotonic()
        server.stop()
        assert time.monotonic() - t0 < 3.0 and not server._thread.is_alive()  # an open stream does not hold it
        assert b"event: state" in stream.read()  # it ends (EOF), having sent the state
    finally:
        server.stop()
    wide = open_web_map(address="0.0.0.0:0")  # not loopback: a token is generated
    try:
        assert wide.generated and wide.server.token and f"?token={wide.server.token}" in wide.url
        port = wide.server.bound.port
        assert _request(f"http://127.0.0.1:{port}/api/scene")[0] == 401
        assert _request(f"http://127.0.0.1:{port}/")[0] == 200
    finally:
        wide.stop()
    with pytest.raises(ValueError):
        hub.publish({"x": float("nan")})  # the document is strict JSON at the boundary
    with pytest.raises(WebError, match="not a loopback address: a token is required"):
        WebServer(hub, WebAddress(host="0.0.0.0", port=0))
    with pytest.raises(WebError, match="--web-control: a token is required"):
        WebServer(hub, WebAddress(host="127.0.0.1", port=0), control=True)
    with pytest.raises(WebError, match=r"--web-token .*missing: cannot read the token"):
        read_token(tmp_path / "missing")
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(WebError, match=r"--web-token .*empty: the file is empty"):
        read_token(tmp_path / "empty")
    assert parse_address(None) == WebAddress(host="127.0.0.1", port=8080)
    assert parse_address("0.0.0.0:0") == WebAddress(host="0.0.0.0", port=0)
    assert parse_address("[::1]:9000") == WebAddress(host="::1", port=9000)
    with pytest.raises(WebError, match="--web 127.0.0.1:http"):
        parse_address("127.0.0.1:http")


def test_a_port_in_use_or_a_missing_token_file_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = ["--connect", "udpin:127.0.0.1:0", "--config", str(PAPER), "--duration", "1", "--json-log"]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main([*run, "--web", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"--web 127.0.0.1:{port}: cannot listen there: ") and err.count("\n") == 1, err
    missing = tmp_path / "nothing"
    assert main([*run, "--web", "127.0.0.1:0", "--web-token", str(missing)]) == 2
    assert capsys.readouterr().err == f"--web-token {missing}: cannot read the token: No such file or directory\n"
    assert main([*run, "--web-control"]) == 2
    assert capsys.readouterr().err == "gcs-planner: --web-token and --web-control need --web [HOST:PORT]\n"


def test_the_camera_footprint_and_the_track_ellipses() -> None:
    cam = Camera(fov_deg=60.0, range_max_m=10_000.0)
    fp = camera_footprint((100.0, 50.0, 80.0), cam)
    r = np.hypot(fp[:, 0] - 100.0, fp[:, 1] - 50.0)
    assert np.allclose(r, 80.0 * math.tan(math.radians(30.0)), rtol=1e-9)  # straight down: a circle
    ahead = camera_footprint((0.0, 0.0, 80.0), cam, pitch_deg=-45.0, yaw_deg=90.0)  # looking east
    assert ahead[:, 0].mean() > 50.0 and abs(ahead[:, 1].mean()) < 1e-6
    short = camera_footprint((0.0, 0.0, 80.0), Camera(fov_deg=60.0, range_max_m=100.0), pitch_deg=0.0)
    assert np.all(np.hypot(short[:, 0], short[:, 1]) <= 100.0 + 1e-9)  # the upper rays end at the range
    assert camera_footprint((0.0, 0.0, -1.0), cam) is None
    cov = np.zeros((2, 4, 4))
    cov[0, :2, :2] = [[9.0, 0.0], [0.0, 4.0]]
    cov[1, :2, :2] = [[4.0, 0.0], [0.0, 16.0]]
    e = track_ellipses(cov)
    assert e[0, :2] == pytest.approx([3.0, 2.0]) and math.isclose(abs(math.cos(e[0, 2])), 1.0)
    assert e[1, :2] == pytest.approx([4.0, 2.0]) and math.isclose(abs(math.sin(e[1, 2])), 1.0)


def _chromium() -> str | None:
    return shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)


@pytest.mark.slow
def test_the_page_in_a_real_browser(served: _Served, tmp_path: Path) -> None:
    """Headless Debian chromium (Playwright's executable_path): no console errors, three aircraft, a circle, live."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium (Debian: apt-get install chromium); .ci/run installs it")
    errors: list[str] = []
    shot = tmp_path / "web-map.png"
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(f"{served.base}/?token={TOKEN}", timeout=15_000)
            page.wait_for_function("window.gcsMap && window.gcsMap.drawn.vehicles === 3", timeout=10_000)
            assert page.locator("#connection").inner_text() == "live"
            assert page.locator("#vehicles .vehicle").count() == 3
            drawn = page.evaluate("window.gcsMap.drawn")
            assert drawn["circles"] >= 1 and drawn["tracks"] > 0
            assert int(page.locator("#circle-count").inner_text()) >= 1
            # it updates: the aircraft's positions (and the time) on the page change within two seconds
            before = page.locator("#vehicles").inner_text()
            t0 = time.monotonic()
            page.wait_for_function("(b) => document.getElementById('vehicles').innerText !== b", arg=before, timeout=2_000)
            waited = time.monotonic() - t0
            page.mouse.move(500, 400)
            assert "E " in page.locator("#cursor").inner_text()
            page.screenshot(path=str(shot))
            # the controls: pause from the page, the daemon's answer shown, the state says so; then resume
            page.click("#btn-pause")
            page.wait_for_function("document.getElementById('answer').innerText.includes('planning paused')", timeout=5_000)
            page.wait_for_selector("#paused:not([hidden])", timeout=3_000)
            page.click("#btn-resume")
            page.wait_for_function("document.getElementById('answer').innerText.includes('planning resumed')", timeout=5_000)
        finally:
            browser.close()
    print(f"web map screenshot: {shot} (updated {waited:.2f} s after the first look)")
    assert errors == []
    assert shot.stat().st_size > 10_000


def test_the_plans_predicted_visible_fraction() -> None:
    """The daemon's chart: the shared circle's F itself; per-group circles weighted by their targets, unflown ones at 0."""
    s = load_scenario(PAPER)
    shared = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=time.perf_counter)
    assert shared.layout == "shared"
    assert predicted_visible(shared) == pytest.approx(shared.circles[0].visibility)
    loiter = replace(s.planner.loiter, layout="groups")
    g = replace(s, planner=replace(s.planner, loiter=loiter))
    groups = build_plan(g.targets, g.vehicles, g, rng=np.random.default_rng(0), clock=time.perf_counter)
    assert groups.layout == "groups" and len(groups.circles) == 3
    n = np.array([c.n_targets for c in groups.circles])
    v = np.array([c.visibility for c in groups.circles])
    assert predicted_visible(groups) == pytest.approx(float(v @ n / n.sum()))
    preview = build_plan(g.targets, (), g, rng=np.random.default_rng(0), clock=time.perf_counter)
    assert len(preview.circles) == 3 and predicted_visible(preview) == 0.0  # no aircraft: nothing seen
