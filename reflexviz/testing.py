"""reflexviz's pytest plugin (installed with the package, entry point ``pytest11``): headless UI
tests of your own, in simulated time.

Fixtures:

- ``reflexviz_session``: a fresh simulated session (the built-in scene, a box), recording into
  pytest's tmp path, its control loop not started: the helpers tick it in simulated time, so a
  test is as fast as the simulation and deterministic.
- ``reflexviz_ui``: a :class:`UI` — the web app on that session, on a free port, driven through
  its own GUI handles and callbacks as a user's clicks drive them (:mod:`reflexviz.app.script`):
  ``press("reach")``, ``set("stable_threshold_deg", 9.5)``, ``move_object(...)``,
  ``wait_for_mode("holding")``, ``run_ticks(n)``, ``angle_at_lift_deg``, ``object_rise_m``.
- ``reflexviz_page``: a :class:`Page` — Debian's Chromium, driven by Playwright, on the app with
  the session's loop running in real time, the page connected before the test starts; skipped,
  with the reason, where Playwright or a Chromium is missing. A failing test leaves a screenshot
  in its tmp path (``failure.png``).

Scenario files (TOML with ``[[step]]`` tables, :mod:`reflexviz.app.script`) are collected as test
items: ``pytest scenarios/`` runs each one headless and reports every step.
"""

from __future__ import annotations

import os
import shutil
import time
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:  # the plugin loads with every pytest run: nothing heavy until a fixture is used
    from reflexviz.app.app import App
    from reflexviz.app.script import Report, ScenarioRunner
    from reflexviz.runtime.session import Frame, Session

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--no-first-run"]
WAIT_S = 30.0  # wall-clock bound of a wait on a running session (a condition, never a pause)


def free_port() -> int:
    """A TCP port nobody listens on now (the app binds the next free one if it is taken meanwhile)."""
    from reflexviz.app.access import free_port

    return free_port()


def chromium() -> str | None:
    """Debian's Chromium (REFLEXVIZ_CHROMIUM names another), or None."""
    path = os.environ.get("REFLEXVIZ_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    return path if os.path.exists(path) else None


def wait_for(predicate: Callable[[], bool], timeout_s: float = WAIT_S, what: str = "the condition") -> None:
    """Poll ``predicate`` (every 5 ms) until it holds; an AssertionError naming ``what`` after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"{what} did not hold within {timeout_s:g} s")
        time.sleep(0.005)


class Ticks:
    """Waits on a session's ticks and modes, not on wall time: a session whose loop runs
    (``running``: started by whoever made this) is watched; one that does not is ticked here, in
    simulated time."""

    def __init__(self, session: Session, running: bool = False):
        self.session, self.running = session, running

    def run_ticks(self, n: int) -> Frame:
        """``n`` more control ticks (paused: as many presses of Step)."""
        start = self.session.frame.tick
        if not self.running:
            for _ in range(n):
                self._tick()
            return self.session.frame
        wait_for(lambda: self.session.frame.tick >= start + n, WAIT_S + n * 0.05, f"{n} ticks")
        return self.session.frame

    def wait_for_mode(self, mode: str, timeout_s: float = 20.0) -> Frame:
        """Until the controller's mode is ``mode`` ("holding", "idle", …): at most ``timeout_s``
        of simulated time (of wall time too, for a running session); an AssertionError saying
        where it stayed otherwise."""
        from reflexviz.control.controller import Phase

        target = Phase(mode)
        if self.running:
            wait_for(lambda: self.session.frame.phase is target, timeout_s,
                     f"mode {mode} (still {self.session.frame.phase.value} at t = {self.session.frame.time:.2f} s)")
            return self.session.frame
        end = self.session.frame.time + timeout_s
        while self.session.frame.phase is not target:
            if self.session.frame.time >= end:
                raise AssertionError(f"mode {mode} not reached in {timeout_s:g} s of simulated time "
                                     f"(still {self.session.frame.phase.value})")
            self._tick()
        return self.session.frame

    def wait_for_request(self, seq: int) -> Frame:
        """Until the request numbered ``seq`` (what a session's request method returns) has been applied."""
        if not self.running:
            self._tick()
        wait_for(lambda: any(a.seq == seq for a in self.session.journal), what=f"request {seq} applied")
        return self.session.frame

    def _tick(self) -> None:
        self.session.tick()


class UI(Ticks):
    """The app on a session, driven through its GUI in simulated time (the steps of a scenario:
    each call is one step and fails the test, with its report line, if its check fails)."""

    def __init__(self, app: App):
        from reflexviz.app.script import Report, ScenarioRunner

        super().__init__(app.session)
        self.app = app
        self.runner: ScenarioRunner = ScenarioRunner(app)
        self.report: Report = Report("ui")

    def step(self, **step: Any) -> str:
        """One scenario step (``press="reach"``, ``wait_until="holding"``, …); its report line."""
        from reflexviz.app.script import check_step

        check_step(step, f"step {len(self.report.results) + 1}")
        before = len(self.report.results)
        self.runner.step(step, self.report, f"step {before + 1}")
        lines = self.report.results[before:]
        failed = [text for ok, text in lines if ok is False]
        if failed:
            raise AssertionError("\n".join(failed))
        return "\n".join(text for _, text in lines)

    def press(self, button: str) -> str:
        """reach, grasp, lift, release, home, reset or step; checks the mode it leads to."""
        return self.step(press=button)

    def set(self, name: str, value: float) -> str:
        """A parameter field, by name (``stable_threshold_deg``); checks the session took it."""
        return self.step(set=name, value=value)

    def method(self, name: str) -> str:
        return self.step(method=name)

    def move_object(self, position: tuple[float, float, float], yaw_deg: float = 0.0) -> str:
        """Drag the object's gizmo there (a teleport when idle, a spring pull during a grasp)."""
        return self.step(object_pose=list(position), yaw_deg=yaw_deg)

    def wait_for_mode(self, mode: str, timeout_s: float = 20.0) -> Frame:
        self.step(wait_until=mode, timeout_s=timeout_s)
        return self.session.frame

    def _tick(self) -> None:
        self.runner._tick()  # renders every few ticks, as the page would see them

    @property
    def angle_at_lift_deg(self) -> float:
        """½(φ₁+φ₂) as the stability decision judged it when the lift began (NaN before)."""
        return self.runner.angle_at_lift

    @property
    def object_rise_m(self) -> float:
        """How far the object is above where it stood at the start (or the last reset or drag)."""
        return float(self.session.frame.object_position[2]) - self.runner.start_z


class Page(Ticks):
    """A Chromium page on the app whose session runs in real time (Playwright's ``page``)."""

    def __init__(self, app: App, page: Any):
        super().__init__(app.session, running=True)
        self.app, self.page = app, page

    def wait_until_connected(self, timeout_s: float = 60.0) -> None:
        """Until the page shows the mode banner and the server counts it as a client."""
        self.page.wait_for_selector("#reflexviz-mode", timeout=timeout_s * 1000)
        wait_for(lambda: len(self.app.server.get_clients()) >= 1, timeout_s, "the page connected")

    def wait_for_banner(self, mode: str, timeout_s: float = 30.0) -> None:
        """Until the page's banner shows ``mode`` (what a person sees, not only the session)."""
        self.page.wait_for_function(f"document.querySelector('#reflexviz-mode')?.dataset.mode === {mode!r}",
                                    timeout=timeout_s * 1000)

    def click(self, button: str, until: Callable[[], bool], timeout_s: float = 30.0, tries: int = 3) -> None:
        """Click the page's button named ``button`` until ``until()`` holds: a click that a page
        busy drawing in software lost is clicked again (at most ``tries`` times)."""
        for k in range(tries):
            self.page.get_by_role("button", name=button, exact=True).click()
            try:
                wait_for(until, timeout_s / tries, f"{button!r} clicked")
                return
            except AssertionError:
                if k == tries - 1:
                    raise


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Iterator[None]:
    """Keep each phase's report on the item, so that the page fixture knows a test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"reflexviz_{report.when}", report)


@pytest.fixture()
def reflexviz_session(tmp_path: Path) -> Iterator[Session]:
    from reflexviz.runtime.session import Session

    session = Session.simulated(record_dir=tmp_path / "episodes")
    try:
        yield session
    finally:
        session.close()


@pytest.fixture()
def reflexviz_ui(reflexviz_session: Session, tmp_path: Path) -> Iterator[UI]:
    from reflexviz.app._quiet import quiet_viser
    from reflexviz.app.app import App

    with quiet_viser():
        app = App(reflexviz_session, port=free_port(), presets_dir=tmp_path / "presets")
        try:
            yield UI(app)
        finally:
            app.close()


@pytest.fixture()
def reflexviz_page(reflexviz_session: Session, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Page]:
    path = chromium()
    if path is None:
        pytest.skip("no Chromium to drive (apt-get install chromium, or set REFLEXVIZ_CHROMIUM)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("Playwright is not installed (pip install playwright; no browser download: it drives Debian's Chromium)")
    from reflexviz.app.app import App

    app = App(reflexviz_session, port=free_port(), presets_dir=tmp_path / "presets")
    app.start()
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(str(tmp_path / "chromium"), executable_path=path,
                                                    args=CHROMIUM_FLAGS, headless=True,
                                                    viewport={"width": 1280, "height": 720})
        try:
            page = Page(app, ctx.new_page())
            page.page.goto(app.url)
            page.wait_until_connected()
            reflexviz_session.start()
            yield page
            failed = getattr(request.node, "reflexviz_call", None)
            if failed is not None and failed.failed:
                page.page.screenshot(path=str(tmp_path / "failure.png"))
        finally:
            ctx.close()
            app.close()


def _is_scenario(path: Path) -> bool:
    try:
        steps = tomllib.loads(path.read_text()).get("step")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return isinstance(steps, list) and bool(steps) and all(isinstance(s, dict) for s in steps)


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    """A TOML file with ``[[step]]`` tables is a scenario (pyproject.toml and presets are not)."""
    if file_path.suffix == ".toml" and _is_scenario(file_path):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ScenarioFailed(Exception):
    def __init__(self, report: Report):
        super().__init__(report.text())
        self.report = report


class ScenarioFile(pytest.File):
    def collect(self) -> Iterator[pytest.Item]:
        yield ScenarioItem.from_parent(self, name=self.path.stem)


class ScenarioItem(pytest.Item):
    """One scenario run headless on a fresh session, every step's line in the report."""

    def runtest(self) -> None:
        from reflexviz.app.script import run_scenario_file

        report = run_scenario_file(self.path)
        self.add_report_section("call", "scenario", report.text())
        for ok, text in report.results:
            self.user_properties.append(("step", f"{'ok' if ok else 'FAIL' if ok is False else '-'} {text}"))
        if not report.ok:
            raise ScenarioFailed(report)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, ScenarioFailed):
            return excinfo.value.report.text()
        if isinstance(excinfo.value, ValueError):  # a malformed scenario names its file and step
            return f"{excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Path, int, str]:
        return self.path, 0, f"scenario: {self.name}"
