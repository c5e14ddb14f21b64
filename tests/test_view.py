"""The interactive HTML view: its figure data against the log, and the page in a real headless browser.

The browser test needs Chromium (Debian's ``chromium`` package) and Playwright for
Python (the ``test`` extra); it drives the system browser, never a downloaded one.
Under CI (``CI=true``) a missing browser is a failure, elsewhere a skip.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from formation_mpc import simulate
from formation_mpc.outputs.series import clearance, leader_edges
from formation_mpc.outputs.view import (
    DIV_ID,
    deviation_color,
    frame_indices,
    robot_color,
    view_figure,
    view_html,
    write_view,
)


@pytest.fixture(scope="module")
def dual_run():
    return simulate(strategy="dual", path="turn", duration_s=2.0, seed=3)


def _robot_traces(figure: dict, frame: dict | None = None) -> list[tuple[dict, dict, dict, dict]]:
    """(disc, heading, prediction, reference) of each robot, from the figure or one frame."""
    data = figure["data"]
    first = next(n for n, t in enumerate(data) if t.get("meta") == "robot")
    count = sum(t.get("meta") == "robot" for t in data)
    if frame is not None:
        offset = frame["traces"].index(first)
        items = frame["data"][offset: offset + 4 * count]
    else:
        items = data[first: first + 4 * count]
    return [tuple(items[4 * i: 4 * i + 4]) for i in range(count)]


def test_frames_cover_every_state_and_robots_are_their_footprints(dual_run):
    log, radius = dual_run.log, dual_run.scenario.settings.robot.radius_m
    figure = view_figure(dual_run.scenario, log)
    frames = figure["frames"]
    assert [int(f["name"]) for f in frames] == list(range(log.states.shape[0]))
    for k in (0, 17, log.states.shape[0] - 1):
        robots = _robot_traces(figure, frames[k])
        assert len(robots) == 4
        for i, (disc, heading, prediction, reference) in enumerate(robots):
            x, y, theta = log.states[k, i, :3]
            points = np.column_stack([disc["x"], disc["y"]])
            np.testing.assert_allclose(np.hypot(points[:, 0] - x, points[:, 1] - y), radius, atol=2e-4)
            hx, hy = np.diff(heading["x"])[0], np.diff(heading["y"])[0]
            assert abs(np.angle(np.exp(1j * (np.arctan2(hy, hx) - theta)))) < 2e-3
            if k < log.steps:
                np.testing.assert_allclose(prediction["x"], log.predictions[k, i, :, 0], atol=1e-4)
                np.testing.assert_allclose(reference["y"], [log.references[k, i, 1]], atol=1e-4)
            else:  # the final state has no plan
                assert prediction["x"] == [] and reference["x"] == [None]
    styles = _robot_traces(figure)
    assert [d["fillcolor"] for d, *_ in styles] == [robot_color(i) for i in range(4)]


def test_payload_shade_follows_the_deviation(dual_run):
    assert deviation_color(0.0, 0.25) == "rgba(0,200,40,0.35)"
    assert deviation_color(0.25, 0.25) == deviation_color(1.0, 0.25) == "rgba(255,0,40,0.35)"
    reds = [int(deviation_color(d, 0.25).split("(")[1].split(",")[0]) for d in np.linspace(0, 0.3, 7)]
    assert reds == sorted(reds) and reds[0] < reds[-1]
    figure = view_figure(dual_run.scenario, dual_run.log)
    payload = figure["data"].index(next(t for t in figure["data"] if t.get("name", "").startswith("payload")))
    log = dual_run.log
    p = log.states[:, :, :2]
    side = [np.abs(np.hypot(*(p[:, a] - p[:, b]).T) - 0.5) for a, b in dual_run.scenario.formation.side_pairs]
    worst = np.max(side, axis=0)
    for frame in figure["frames"][::9]:
        k = int(frame["name"])
        moving = frame["data"][frame["traces"].index(payload)]
        assert moving["fillcolor"] == deviation_color(worst[k], 0.25)


def test_leader_graph_in_force(dual_run):
    scenario = dual_run.scenario
    # dual: the front pair couple to each other, each rear robot to the robot ahead in its column
    assert leader_edges(scenario, "dual") == [(0, 1), (1, 0), (2, 0), (3, 1)]
    hybrid = simulate(strategy="hybrid", path="turn", duration_s=0.2)
    assert leader_edges(hybrid.scenario, "single") == [(1, 0), (2, 0), (3, 0)]
    assert leader_edges(hybrid.scenario, "dual") == [(0, 1), (1, 0), (2, 0), (3, 1)]
    # a non-hybrid run keeps its own graph whatever the log says
    assert leader_edges(scenario, "single") == leader_edges(scenario, None)


def test_time_series_and_cursor(dual_run):
    log, radius = dual_run.log, dual_run.scenario.settings.robot.radius_m
    figure = view_figure(dual_run.scenario, log)
    by_name = {t["name"]: t for t in figure["data"]}
    p = log.states[:, :, :2]
    direct = np.min([np.hypot(*(p[:, a] - p[:, b]).T) for a in range(4) for b in range(a + 1, 4)], axis=0)
    np.testing.assert_allclose(by_name["clearance"]["y"], direct - 2 * radius, atol=1e-4)
    np.testing.assert_allclose(by_name["robot 3 speed"]["y"], log.states[:, 3, 3], atol=1e-4)
    np.testing.assert_allclose(by_name["robots 0-2"]["y"], np.hypot(*(p[:, 0] - p[:, 2]).T), atol=1e-4)
    cursors = [n for n, t in enumerate(figure["data"]) if t.get("name") == "now"]
    assert len(cursors) == 3
    frame = figure["frames"][23]
    for c in cursors:
        assert frame["data"][frame["traces"].index(c)]["x"] == [round(float(log.t[23]), 4)] * 2


def test_frame_indices_keep_the_last_state():
    assert list(frame_indices(5, 600)) == [0, 1, 2, 3, 4]
    idx = frame_indices(1001, 100)
    assert idx.size <= 100 and idx[0] == 0 and idx[-1] == 1000


def test_page_is_self_contained(dual_run, tmp_path):
    html = view_html(dual_run.scenario, dual_run.log)
    assert html.count("<script") >= 2 and 'src="http' not in html and "cdn.plot.ly/plotly" not in html
    assert f'id="{DIV_ID}"' in html and len(html) > 3_000_000  # plotly.js itself is embedded
    path = write_view(dual_run.scenario, dual_run.log, tmp_path / "view.html")
    assert path.read_text(encoding="utf-8") == html


# -- in a real browser ------------------------------------------------------------------------------


def _chromium() -> str:
    """Path of the system Chromium; a skip, or under CI a failure, when it or Playwright is missing."""
    in_ci = os.environ.get("CI", "").lower() == "true"
    missing = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing = "Playwright for Python is not installed (pip install '.[test]')"
    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if missing is None and executable is None:
        missing = "Chromium is not installed (apt-get install -y chromium)"
    if missing is not None:
        if in_ci:
            pytest.fail(f"browser test under CI: {missing}")
        pytest.skip(missing)
    return str(executable)


def _pixel(page, x: float, y: float, panel: str = "") -> tuple[float, float]:
    """Page pixel of point (x, y) of a panel: the scene (m), or ``panel="4"`` the clearance (s, m)."""
    script = """([x, y, id, n]) => {
        const gd = document.getElementById(id), L = gd._fullLayout, box = gd.getBoundingClientRect();
        const ax = L['xaxis' + n], ay = L['yaxis' + n];
        return [box.left + ax._offset + ax.l2p(x), box.top + ay._offset + ay.l2p(y)];
    }"""
    return tuple(page.evaluate(script, [x, y, DIV_ID, panel]))


def test_view_in_headless_chromium(cli, tmp_path):
    executable = _chromium()
    from PIL import Image
    from playwright.sync_api import sync_playwright

    out = tmp_path / "D"
    code, _, err = cli("run", "--strategy", "dual", "--path", "turn", "--duration", "3", "--out", str(out))
    assert code == 0, err
    code, _, err = cli("view", str(out))
    assert code == 0, err
    from formation_mpc import RunResult

    run = RunResult.load(out)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 800}, device_scale_factor=1)
            problems: list[str] = []
            outside: list[str] = []
            page.on("console", lambda m: m.type == "error" and problems.append(f"{m.type}: {m.text}"))
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))

            def offline(route):
                if route.request.url.startswith(("file:", "data:", "blob:")):
                    route.continue_()
                else:
                    outside.append(route.request.url)
                    route.abort()

            page.route("**/*", offline)
            page.goto((out / "view.html").as_uri())
            page.wait_for_function(f"() => document.getElementById('{DIV_ID}')?._fullLayout?.sliders?.length")
            page.wait_for_timeout(300)
            shot = tmp_path / "view.png"
            page.screenshot(path=str(shot))
            pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)
            # not blank: a good share of the page is drawn, in many colours
            assert np.mean(np.any(pixels < 235, axis=2)) > 0.03
            assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200
            # four robots: four disc traces, and each disc's own colour at its place on screen
            robots = page.evaluate(f"() => document.getElementById('{DIV_ID}').data"
                                   ".filter(t => t.meta === 'robot').length")
            assert robots == 4
            radius = run.scenario.settings.robot.radius_m
            for i in range(4):
                x, y, theta = run.log.states[0, i, :3]
                # half a radius back and to the side: inside the disc, clear of the heading line, the
                # prediction, and the payload and leader-graph lines (those run along the square's sides)
                side = theta + 0.75 * np.pi
                px, py = _pixel(page, x + 0.5 * radius * np.cos(side), y + 0.5 * radius * np.sin(side))
                patch = pixels[int(round(py)) - 1: int(round(py)) + 2, int(round(px)) - 1: int(round(px)) + 2]
                want = np.array([int(robot_color(i)[c: c + 2], 16) for c in (1, 3, 5)])
                assert np.max(np.abs(np.median(patch.reshape(-1, 3), axis=0) - want)) <= 12, (i, patch)

            def shown_time() -> tuple[float, float]:
                texts = page.evaluate("() => Array.from(document.querySelectorAll('text'))"
                                      ".map(t => t.textContent).filter(s => s.startsWith('t = '))")
                return tuple(float(s.split()[2]) for s in texts[:2])  # the slider's and the title's

            assert shown_time() == (0.0, 0.0)
            disc_x0 = page.evaluate(f"() => document.getElementById('{DIV_ID}').data"
                                    ".find(t => t.meta === 'robot').x[0]")
            page.get_by_text("Play", exact=True).click()
            page.wait_for_timeout(1500)
            page.get_by_text("Pause", exact=True).click()
            page.wait_for_timeout(200)
            paused = shown_time()
            assert paused[0] > 0.2 and paused[0] == paused[1]
            page.wait_for_timeout(500)
            assert shown_time() == paused  # paused means paused
            moved = page.evaluate(f"() => document.getElementById('{DIV_ID}').data"
                                  ".find(t => t.meta === 'robot').x[0]")
            assert moved > disc_x0 + 0.1  # robot 0 drove forward (+x) on screen
            page.screenshot(path=str(tmp_path / "view_played.png"))
            # clicking the clearance curve at t = 2 s jumps there
            target = int(np.argmin(np.abs(run.log.t - 2.0)))
            y_value = float(clearance(run.log.states, np.full(4, radius))[target])
            spot = _pixel(page, float(run.log.t[target]), y_value, panel="4")
            page.mouse.click(*spot)
            page.wait_for_timeout(400)
            jumped = shown_time()
            assert jumped[0] == pytest.approx(2.0, abs=0.06) and jumped[0] == jumped[1]
            # the scene follows the team (4 m wide) or shows the whole path
            x_range = f"() => document.getElementById('{DIV_ID}')._fullLayout.xaxis.range"
            width = np.diff(page.evaluate(x_range))[0]
            assert width == pytest.approx(4.0, rel=0.01)
            page.get_by_text("Whole path", exact=True).click()
            page.wait_for_timeout(300)
            lo, hi = page.evaluate(x_range)
            centre_x = run.scenario.centerline.x
            assert lo < centre_x.min() and hi > centre_x.max()
            page.get_by_text("Follow the team", exact=True).click()
            page.wait_for_timeout(300)
            lo, hi = page.evaluate(x_range)
            team_x = np.mean(run.log.states[:, :, 0], axis=1)
            assert hi - lo == pytest.approx(4.0, rel=0.01) and lo < team_x.max() and hi > team_x.min()
            assert problems == []
            assert outside == []  # nothing asked for the network
        finally:
            browser.close()
    keep = os.environ.get("FORMATION_MPC_KEEP_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        for name in ("view.png", "view_played.png"):
            shutil.copy(tmp_path / name, Path(keep) / name)
