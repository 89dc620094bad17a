"""The live view (`quadswarm gcs --view`) and the replay (`quadswarm view RUN.csv`) in a real browser.

Real parts only: five agent processes at --speedup 10, the formation service as its own process
(`quadswarm gcs ... --view 127.0.0.1:0 --record RUN.csv`), and Debian's Chromium, headless, driven by
Playwright. One page watches the whole run, as a user would: it loads with no console error, updates
at 10 Hz or more, shows every vehicle, draws something, marks a SIGKILLed agent lost within 5 s, and
plots the R_i the service itself recorded. The record is then replayed in the same page. Before
the run, a page of 250 vehicles (the bench's synthetic swarm) must stay at 10 Hz or more.
"""
import io
import os
import queue
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from quadswarm.__main__ import main as quadswarm_main
from quadswarm.gcs import flags
from quadswarm.gcs.record import read_csv
from quadswarm.testing import Swarm
from tests.agentproc import REPO, agent_cmd, stop_process

CHROMIUM = "/usr/bin/chromium"
SPEED = 10
COUNT = 5
STARTS = [(0, 0, 0), (-2, -2, 0), (-2, 2, 0), (2, -2, 0), (2, 2, 0)]
KILLED = 5                      # a follower, SIGKILLed mid-run
LOST_WITHIN_S = 5.0             # issue 11: the page says "lost" within 5 s (the link timeout is 3.5 s)
MIN_RATE_HZ = 10.0              # issue 11: updates at 10 Hz or more
# JSON carries millimetres, the CSV micrometres: the same number differs by at most half a millimetre
R_TOL_M = 0.0006


class Proc:
    """A quadswarm subprocess whose stdout lines are collected from a thread."""

    def __init__(self, *args):
        self.p = subprocess.Popen(agent_cmd(*args), cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue = queue.Queue()
        self.seen: list = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout: float) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                assert self.p.poll() is None, f"exited {self.p.returncode}: {self.seen[-5:]}"
                continue
            self.seen.append(line)
            m = re.search(pattern, line)
            if m:
                return m
        pytest.fail(f"no line matching {pattern!r} within {timeout} s: {self.seen[-5:]}")

    def stop(self, sig=signal.SIGINT) -> int | None:
        return stop_process(self.p, sig, timeout=30)


class Page:
    """A page of the browser that keeps every console error and uncaught exception."""

    def __init__(self, browser):
        self.page = browser.new_page(viewport={"width": 1600, "height": 1000})
        self.errors: list = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))


@pytest.fixture(scope="module")
def chromium():
    """Debian's Chromium, headless, under Playwright (its own browser download is not used)."""
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"{CHROMIUM} missing: `make test` installs it (apt-get install chromium)")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory, chromium):
    where = tmp_path_factory.mktemp("view")
    csv = str(where / "run.csv")
    # on-board avoidance off: the agents fly the service's setpoints alone
    with Swarm(COUNT, speedup=SPEED, layout=STARTS, params={"AVD_ENABLE": 0}, workdir=where / "quadswarm") as swarm:
        gcs = Proc("gcs", "--count", str(COUNT), "--base-port", str(swarm.base_port), "--speedup-hint", str(SPEED),
                   "--shape", "circle", "--size", "1.5", "--path", "0,0,-2;4,0,-2", "--dwell", "4", "--duration", "0",
                   "--start-timeout", "60", "--max-wall", "150", "--record", csv, "--view", "127.0.0.1:0")
        try:
            url = gcs.wait_line(r"live view on (http://\S+)", 20).group(1)
            page = Page(chromium)
            page.page.goto(url)
            gcs.wait_line(r"formation started", 90)
            yield {"gcs": gcs, "swarm": swarm, "page": page.page, "errors": page.errors, "csv": csv}
        finally:
            gcs.stop()


@pytest.fixture(scope="module")
def record(live):
    """The run ended (SIGINT: the service reports and writes its CSV): the CSV's columns."""
    _wait(live["page"], "qsView.series('R', 2).length >= 10", 60)
    assert live["gcs"].stop() == 0
    live["page"].wait_for_function("qsView.state().ended", timeout=10_000)
    return read_csv(live["csv"])


def rows_by_t(record) -> dict:
    """{t: the first row at t} (after a stall of the loop the record may repeat a t)."""
    out = {}
    for i, t in enumerate(record["t"]):
        out.setdefault(round(t, 4), i)
    return out


def _wait(page, js: str, timeout_s: float, arg=None):
    page.wait_for_function(js, arg=arg, timeout=timeout_s * 1000)


def test_250_vehicles_stay_smooth(chromium):
    """The issue's size: 250 vehicles (the synthetic service of tests/bench_view.py, driven as the loop
    drives the view): the page takes 10 frames a second or more and draws 10 or more a second. First
    in the file, before the live run's agents share the machine."""
    from tests.bench_view import PASS_S, SyntheticService
    from quadswarm.gcs.view.observer import LiveView
    svc = SyntheticService(250)
    view = LiveView(("127.0.0.1", 0), out=open(os.devnull, "w"))
    stop = threading.Event()

    def loop():
        t = 0.0
        while not stop.wait(PASS_S):
            t += PASS_S
            fleet = svc.snapshot(t)
            svc.recorder.tick(t, fleet, svc)
            view.tick(t, fleet, svc)

    driver = threading.Thread(target=loop, daemon=True)
    driver.start()
    b = Page(chromium)
    try:
        page = b.page
        page.goto(view.server.url)
        _wait(page, "qsView.state().received >= 30", 30)      # 2 s: the browser's own start is over
        s0, w0 = page.evaluate("qsView.state()"), time.monotonic()
        _wait(page, f"qsView.state().received >= {s0['received'] + 60}", 20)
        s1, wall = page.evaluate("qsView.state()"), time.monotonic() - w0
        rate, draws = (s1["received"] - s0["received"]) / wall, (s1["draws"] - s0["draws"]) / wall
        assert rate >= MIN_RATE_HZ and draws >= MIN_RATE_HZ, f"{rate:.1f} frames/s, {draws:.1f} draws/s"
        assert page.text_content("#count") == "250" and page.locator("#vehicles tbody tr").count() == 250
        assert b.errors == []
    finally:
        stop.set()
        driver.join(5)
        view.finish(svc)
        b.page.close()


def test_page_loads_without_console_errors(live):
    page = live["page"]
    _wait(page, "qsView.state().received >= 20", 60)
    assert page.title() == "quadswarm view"
    assert live["errors"] == []


def test_updates_at_10_hz_or_more_one_message_each(live):
    page = live["page"]
    r0, w0 = page.evaluate("qsView.state().received"), time.monotonic()
    _wait(page, f"qsView.state().received >= {r0 + 30}", 10)
    rate = (page.evaluate("qsView.state().received") - r0) / (time.monotonic() - w0)
    assert rate >= MIN_RATE_HZ, f"{rate:.1f} Hz"
    # one message carries the whole swarm: every vehicle's position and the metrics
    f = page.evaluate("qsView.frame()")
    assert len(f["ids"]) == COUNT and len(f["pos"]) == 3 * COUNT and len(f["R"]) == COUNT - 1


def test_shows_every_vehicle_with_sysid_mode_and_armed(live):
    page = live["page"]
    # the table is refreshed 4 times a second: wait for a refresh with every vehicle flying
    _wait(page, """[...document.querySelectorAll("#vehicles tbody tr")].filter(
                     (r) => [2, 3, 4].map((c) => r.cells[c].textContent).join() === "GUIDED,armed,ok").length === %d""" % COUNT, 10)
    assert sorted(page.evaluate("qsView.vehicles()")) == list(range(1, COUNT + 1))
    assert page.text_content("#count") == str(COUNT)
    rows = page.locator("#vehicles tbody tr")
    assert rows.count() == COUNT
    cells = [rows.nth(i).locator("td").all_text_contents() for i in range(COUNT)]
    assert [c[0] for c in cells] == [str(k) for k in range(1, COUNT + 1)]
    assert all(c[2] == "GUIDED" and c[3] == "armed" and c[4] == "ok" for c in cells), cells
    assert cells[0][1] == "leader" and all(c[1] == "follower" for c in cells[1:])


def test_screenshot_is_not_blank(live):
    from PIL import Image
    png = live["page"].locator("#top").screenshot()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)
    assert img.std() > 5.0, img.std()
    # the vehicles, targets and trails are drawn in colour (the grid and the text are grey): a vehicle's
    # disc is 2.5 px in radius at the least, about 20 px whatever its colour (ok, lost) or the scale
    coloured = (img.max(axis=2) - img.min(axis=2) > 60).sum()
    assert coloured >= 20 * COUNT, coloured


def test_killed_vehicle_turns_lost_within_5_s(live):
    page = live["page"]
    assert page.evaluate(f"qsView.link({KILLED})") == "ok"
    t_kill = time.monotonic()
    live["swarm"].kill(KILLED)
    # the view's drawing, the table's row and the header's count all say so
    _wait(page, f"""qsView.link({KILLED}) === 'lost' && document.querySelector("#lost").textContent === '1'
                    && document.querySelector("#vehicles tr[data-sysid='{KILLED}'].lost td.link")?.textContent === 'lost'""",
          LOST_WITHIN_S + 1)
    elapsed = time.monotonic() - t_kill
    assert elapsed <= LOST_WITHIN_S, elapsed


def test_plotted_R_matches_the_service_record(live, record):
    page = live["page"]
    row_at = rows_by_t(record)
    compared = 0
    for s in range(2, COUNT + 1):
        pts = np.array(page.evaluate("([k, s]) => qsView.series(k, s)", ["R", s]))
        assert len(pts) >= 10, (s, len(pts))
        idx = [row_at[round(t, 4)] for t in pts[:, 0]]       # every plotted instant is a recorded one
        err = np.abs(record[f"R_{s}"][idx] - pts[:, 1])
        assert np.nanmax(err) <= R_TOL_M, (s, np.nanmax(err))
        compared += len(pts)
    assert compared >= 40
    assert live["errors"] == []


def test_replay_of_the_record_with_a_slider(live, record, chromium):
    view = Proc("view", live["csv"], "--listen", "127.0.0.1:0")
    try:
        url = view.wait_line(r"on (http://\S+)", 20).group(1)
        b = Page(chromium)
        try:
            page = b.page
            page.goto(url)
            _wait(page, "qsView.state().frames > 0", 20)
            n = page.evaluate("qsView.state().frames")
            assert n == len(record["t"])
            assert page.locator("#slider").is_visible()
            # half way through: the vehicles the record holds at that row, R_i as recorded
            k = n // 2
            page.evaluate(f"qsView.seek({k})")
            f = page.evaluate("qsView.frame()")
            present = sorted(s for s in range(1, COUNT + 1) if np.isfinite(record[f"v{s}_n"][k]))
            assert sorted(f["ids"]) == present and f["t"] == pytest.approx(record["t"][k], abs=1e-4)
            for s, r in zip(f["fol"], f["R"]):
                assert abs(r - record[f"R_{s}"][k]) <= R_TOL_M
            # the whole plotted series: one point for every recorded instant
            pts = np.array(page.evaluate("([k, s]) => qsView.series(k, s)", ["R", 2]))
            want = [(t, record["R_2"][i]) for t, i in rows_by_t(record).items() if np.isfinite(record["R_2"][i])]
            assert len(pts) == len(want)
            assert np.max(np.abs(pts - np.array(want))) <= R_TOL_M
            assert b.errors == []
        finally:
            page.close()
    finally:
        assert view.stop(signal.SIGTERM) == 0


@pytest.mark.fast
@pytest.mark.parametrize("content, needle", [
    (None, "No such file"),
    ("", "empty"),
    ("t,leader\n0,1\n", "needs the columns"),
    ("t,leader,v1_n,v1_e,v1_d\nx,1,0,0,0\n", "not a number"),
])
def test_view_of_a_bad_file_is_one_line_and_exit_2(tmp_path, content, needle, capsys):
    path = tmp_path / "run.csv"
    if content is not None:
        path.write_text(content)
    assert quadswarm_main(["view", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.fast
@pytest.mark.parametrize("argv, want", [
    (["--view"], ("127.0.0.1", 8080)),
    (["--view", "9000"], ("127.0.0.1", 9000)),
    (["--view", "0.0.0.0:9000"], ("0.0.0.0", 9000)),
    ([], None),
])
def test_view_flag(argv, want):
    assert flags.config_from_argv(["--count", "2", *argv]).run.view == want


@pytest.mark.fast
@pytest.mark.parametrize("value", ["abc", "host:80", "1.2.3.4:99999", "::1:80"])
def test_view_flag_mistakes_exit_2(value, capsys):
    assert flags.config_from_argv(["--count", "2", "--view", value]) == 2
    assert "--view" in capsys.readouterr().err
