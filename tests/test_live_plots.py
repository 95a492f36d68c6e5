"""Live plots: the row buffer, the loopback HTTP server, the feed's rows against the CSV log of the
same run, and a headless Chromium showing the curves grow while a simulation runs.

Independent references: the CsvLogger's rows of the same simulation (a separate system reading
the same outputs), with the position error, |B| and |f| recomputed here with numpy from the logged
components; the page's own uPlot data read back from the browser.
"""
from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from magdrake.live_plots import LivePlotServer, PlotBuffer
from magdrake.scenario_io import load_scenario
from magdrake.systems.visualization import CHROMIUM_ARGS, find_chromium, live_plot_charts, open_meshcat

BROWSER_TIMEOUT_MS = 600_000  # only stops a hung browser: every wait below is for a condition
needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="Chromium not installed (/usr/bin/chromium absent): apt-get install -y chromium")


def _get(url: str):
    with urllib.request.urlopen(url, timeout=30) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


# ---------------------------------------------------------------------------------------------
# Buffer and server
# ---------------------------------------------------------------------------------------------
def test_buffer_rows_runs_and_thinning():
    b = PlotBuffer(max_rows=4)
    b.start([{"title": "a", "unit": "mm", "series": ["x", "y"]}], "t")
    run = b.layout()["run"]
    for k in range(4):
        b.push(0.1 * k, [k, 2 * k])
    assert b.since(0)["total"] == 4 and b.since(3)["rows"] == [[0.30000000000000004, 3.0, 6.0]]
    b.push(0.1 * 3, [9, 9])  # the same time again (a forced publish): the row is replaced
    assert len(b) == 4 and b.since(3)["rows"][0][1:] == [9.0, 9.0]
    b.push(0.5, [float("nan"), 1.0])  # 5 rows > 4: every other one dropped, a new run for readers
    d = b.since(0)
    assert d["run"] == run + 1 and [r[0] for r in d["rows"]] == [0.0, 0.2, 0.5] and d["rows"][-1][1] is None
    b.push(0.1, [1, 1])  # time went back: a reset simulator, a new run
    assert b.since(0)["run"] == run + 2 and b.since(0)["total"] == 1
    with pytest.raises(ValueError, match="expected 2 values"):
        b.push(0.2, [1.0])


def test_server_routes_on_loopback():
    with LivePlotServer() as srv:
        assert srv.url.startswith("http://127.0.0.1:")
        srv.start_run([{"title": "position error", "unit": "mm", "series": ["cap"]}], "demo")
        srv.push(0.0, [1.0])
        srv.push(0.01, [2.0])
        code, ctype, body = _get(srv.url)
        assert code == 200 and ctype.startswith("text/html") and b"uPlot.iife.min.js" in body
        lay = json.loads(_get(srv.url + "layout.json")[2])
        assert lay["title"] == "demo" and lay["charts"][0]["series"] == ["cap"]
        d = json.loads(_get(f"{srv.url}data?run={lay['run']}&since=1")[2])
        assert d == {"run": lay["run"], "total": 2, "rows": [[0.01, 2.0]]}
        d = json.loads(_get(f"{srv.url}data?run={lay['run'] - 1}&since=1")[2])  # another run: all rows
        assert len(d["rows"]) == 2
        code, ctype, body = _get(srv.url + "static/vendor/uplot-1.6.32/uPlot.iife.min.js")
        assert code == 200 and "javascript" in ctype and b"uPlot" in body
        assert b"MIT" in _get(srv.url + "static/vendor/uplot-1.6.32/LICENSE")[2]
        for bad in ("static/../server.py", "static/%2e%2e/buffer.py", "nothing", "data?since=x"):
            with pytest.raises(urllib.error.HTTPError):
                _get(srv.url + bad)


def test_charts_from_logged_columns():
    cols = (["cap.x_m", "cap.y_m", "cap.z_m", "cap.desired_x_m", "cap.desired_y_m", "cap.desired_z_m",
             "cap.field_x_T", "cap.field_y_T", "cap.field_z_T", "cap.force_x_N", "cap.force_y_N", "cap.force_z_N",
             "coils.hx_A", "cap.contact_normal_N", "cap.contact_friction_N", "arm.q1_rad", "rod.tip_field_T",
             "rod.insertion_m"])
    charts = {c["title"]: c for c in live_plot_charts(cols)}
    assert list(charts) == ["position error", "field magnitude", "magnetic force", "contact force", "coil currents",
                            "arm joints", "rod insertion"]
    assert charts["position error"]["unit"] == "mm" and charts["position error"]["series"] == ["cap"]
    assert charts["field magnitude"]["series"] == ["cap", "rod tip"]
    assert charts["contact force"]["series"] == ["cap normal", "cap friction"]
    assert charts["arm joints"]["calc"][0] == ("value", [15], pytest.approx(180 / np.pi))
    assert live_plot_charts(["cap.heading_x"]) == []


# ---------------------------------------------------------------------------------------------
# The feed in a real diagram, against the CSV log of the same run
# ---------------------------------------------------------------------------------------------
class _Recorder:
    url = "http://127.0.0.1:9/"

    def __init__(self):
        self.layouts, self.rows = [], []

    def start_run(self, charts, title=""):
        self.layouts.append((charts, title))
        self.rows = []

    def push(self, t, values):
        self.rows.append([t] + list(values))


def test_feed_rows_match_the_log(tmp_path):
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import build_simulation, set_initial_conditions

    rec = _Recorder()
    s = load_scenario("demo_capsule_helmholtz", ["simulation.duration=0.2"])
    sim = build_simulation(s, tmp_path, meshcat=open_meshcat(port=0), live_plots=rec)
    feed = sim.handles["viz"].live_feed
    assert feed.period == pytest.approx(0.01)  # 1 / log_rate (duration / 2000 is smaller)
    simulator = Simulator(sim.diagram)
    set_initial_conditions(sim, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    charts, title = rec.layouts[-1]
    assert title == "demo_capsule_helmholtz"
    assert [c["title"] for c in charts] == ["position error", "field magnitude", "magnetic force", "coil currents"]
    rows = np.array(rec.rows)
    data = sim.logger.data(sim.logger.GetMyContextFromRoot(simulator.get_context()))
    cols = {c: i for i, c in enumerate(sim.logger.columns)}
    # Same times (the log and the feed both at 100 Hz); the feed's values recomputed from the log.
    n = min(len(rows), len(data))
    assert n >= 20
    np.testing.assert_allclose(rows[:n, 0], data[:n, 0], atol=1e-12)
    g = lambda keys: data[:n, [cols[k] for k in keys]]
    err = 1e3 * np.linalg.norm(g(["capsule.x_m", "capsule.y_m", "capsule.z_m"])
                               - g(["capsule.desired_x_m", "capsule.desired_y_m", "capsule.desired_z_m"]), axis=1)
    B = 1e3 * np.linalg.norm(g(["capsule.field_x_T", "capsule.field_y_T", "capsule.field_z_T"]), axis=1)
    f = 1e3 * np.linalg.norm(g(["capsule.force_x_N", "capsule.force_y_N", "capsule.force_z_N"]), axis=1)
    np.testing.assert_allclose(rows[:n, 1], err, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rows[:n, 2], B, rtol=1e-9)
    np.testing.assert_allclose(rows[:n, 3], f, rtol=1e-9)
    np.testing.assert_allclose(rows[:n, 4:10], g([f"hm_coils.{c}_A" for c in ("hx", "hy", "hz", "mx", "my", "mz")]))
    assert err[-1] > err[0] >= 0 and np.all(B > 1.0)  # the capsule moves off its start; a 2 mT field
    # A reset and a second run start a new run of the sink with the same rows.
    first = rec.rows
    simulator.get_mutable_context().SetTimeStateAndParametersFrom(sim.diagram.CreateDefaultContext())
    set_initial_conditions(sim, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    assert len(rec.layouts) == 2
    np.testing.assert_allclose(np.array(rec.rows), np.array(first), rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# Headless Chromium: the curves grow while the run goes on; Meshcat links the page
# ---------------------------------------------------------------------------------------------
@needs_chromium
def test_live_page_grows_during_a_run_in_headless_chromium(tmp_path):
    """The simulation runs in this thread (Meshcat must be driven from the thread that made it);
    Chromium, driven by Playwright from another thread, opens the page first, then watches it."""
    from magdrake.runner import run_scenario

    meshcat = open_meshcat(port=0)
    server = LivePlotServer()
    # Paced at 0.5 x real time (4 s of wall clock): the page sees the rows arrive.
    s = load_scenario("demo_capsule_helmholtz", ["simulation.duration=2",
                                                 "simulator_config.target_realtime_rate=0.5"])
    ready, done = threading.Event(), threading.Event()
    shared: dict = {"seen": []}
    browser = threading.Thread(target=_watch_live_page, args=(server, meshcat.web_url(), tmp_path, ready, done, shared))
    browser.start()
    try:
        while not ready.wait(1.0):  # the page is open and polling (or the browser thread failed)
            assert browser.is_alive(), shared.get("error")
        shared["running"] = True
        result = run_scenario(s, tmp_path / "run", meshcat=meshcat, live_plots=server)
        shared["running"] = False
        shared["total"] = len(server.buffer)
        done.set()
        browser.join()
    finally:
        done.set()
        browser.join()
        server.close()
    assert "error" not in shared, shared["error"]
    assert result["status"] == "ok"
    seen = shared["seen"]
    ns = [n for n, _ in seen]
    assert len(ns) == 3 and ns == sorted(ns) and len(set(ns)) == 3 and any(running for _, running in seen), seen
    assert shared["total"] == 201 and shared["last"] == pytest.approx(2.0)  # every 0.01 s from 0 to 2 s
    assert shared["titles"] == ["position error [mm]", "field magnitude [mT]", "magnetic force [mN]",
                                "coil currents [A]"]
    assert shared["link"] == "Live plots (new tab)"
    assert len(set(shared["columns"])) == 2  # two charts a row in a 1280 px window
    # The curves are drawn: coloured (non-grey) pixels in the charts, far more than the legend's
    # colour squares alone (about 50 pixels a series).
    from PIL import Image

    img = np.asarray(Image.open(tmp_path / "live.png").convert("RGB"), float) / 255
    assert np.sum(img.max(axis=2) - img.min(axis=2) > 0.3) > 1500


def _watch_live_page(server, meshcat_url, tmp_path, ready, done, shared):
    from playwright.sync_api import sync_playwright

    points = ("(window.magdrakeLive && window.magdrakeLive.charts.length ? "
              "window.magdrakeLive.charts[0].data[0].length : 0)")
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=find_chromium(), headless=True, args=list(CHROMIUM_ARGS),
                                         timeout=BROWSER_TIMEOUT_MS, handle_sigint=False, handle_sigterm=False,
                                         handle_sighup=False)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                errors = []
                page.on("pageerror", lambda e: errors.append(str(e)))
                page.goto(server.url, wait_until="load", timeout=BROWSER_TIMEOUT_MS)
                page.wait_for_function("window.magdrakeLive !== undefined", timeout=BROWSER_TIMEOUT_MS)
                ready.set()
                # Growing: three successive observations with more points each, while the run goes on.
                page.wait_for_function(f"{points} >= 3", timeout=BROWSER_TIMEOUT_MS, polling=50)
                for _ in range(3):
                    n = page.evaluate(points)
                    shared["seen"].append((n, bool(shared.get("running"))))
                    page.wait_for_function(f"{points} > {n}", timeout=BROWSER_TIMEOUT_MS, polling=50)
                done.wait()
                page.wait_for_function(f"{points} >= {shared['total']}", timeout=BROWSER_TIMEOUT_MS, polling=100)
                shared["titles"] = page.evaluate(
                    "window.magdrakeLive.charts.map(u => u.root.querySelector('.u-title').textContent)")
                shared["last"] = page.evaluate("window.magdrakeLive.charts[0].data[0].slice(-1)[0]")
                page.screenshot(path=str(tmp_path / "live.png"))
                shared["columns"] = page.evaluate("window.magdrakeLive.charts.map(u => Math.round(u.root"
                                                  ".getBoundingClientRect().left))")
                # The Meshcat view links the page: a control whose label is the link.
                page.goto(meshcat_url, wait_until="load", timeout=BROWSER_TIMEOUT_MS)
                link = page.wait_for_selector(f'a[href="{server.url}"]', state="attached", timeout=BROWSER_TIMEOUT_MS)
                shared["link"] = link.text_content()
                if errors:
                    shared["error"] = f"page errors: {errors}"
            finally:
                browser.close()
    except Exception as exc:  # reported by the test in the main thread
        shared["error"] = f"{type(exc).__name__}: {exc}"
        ready.set()
