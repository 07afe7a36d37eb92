"""The pytest plugin as a user meets it: their own pytest, in a folder of their own, runs the
README's example and collects scenario files, each step reported; the fixtures' helpers wait on
ticks and modes."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from test_api import readme_snippet

SCENARIOS = Path(__file__).parent / "scenarios"


@pytest.mark.slow
def test_a_users_pytest_runs_the_readme_example_and_collects_scenarios(tmp_path):
    (tmp_path / "test_my_grasp.py").write_text(readme_snippet("Test your own scenarios"))
    (tmp_path / "scenarios").mkdir()
    shutil.copy(SCENARIOS / "cfgd_rotated_box.toml", tmp_path / "scenarios")
    (tmp_path / "scenarios" / "too_soon.toml").write_text(
        'name = "holding before it grasped"\n[[step]]\npress = "grasp"\n[[step]]\nexpect_mode = "holding"\n')
    (tmp_path / "scenarios" / "preset.toml").write_text("[controller]\nmethod = 'pgd'\n")  # not a scenario
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", str(tmp_path)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    out = run.stdout
    assert run.returncode == 1 and "1 failed, 2 passed" in out, out[-3000:]
    assert "PASSED scenarios/cfgd_rotated_box.toml::cfgd_rotated_box" in out
    assert "PASSED test_my_grasp.py::test_cfgd_lifts_a_rotated_box" in out
    assert "ok    step 6: reached adjusting" in out and "ok    step 11: object rose" in out  # every step reported
    assert "FAIL  step 2: mode is holding (mode closing)" in out and "FAILED (1 of 2)" in out


def test_the_ui_fixture_waits_on_modes_and_ticks_in_simulated_time(reflexviz_ui):
    ui = reflexviz_ui
    assert ui.run_ticks(3).tick == 3 and ui.session.frame.time == pytest.approx(0.015)
    ui.press("grasp")
    frame = ui.wait_for_mode("idle", timeout_s=10)  # a close on nothing from home ends idle
    ui.app.render(frame)
    assert "closed on nothing" in ui.app.banner.content, ui.app.banner.content
    with pytest.raises(AssertionError, match=r"step \d+: reached holding \(still idle after 0.1 s\)"):
        ui.wait_for_mode("holding", timeout_s=0.1)
    with pytest.raises(AssertionError, match="mode is lifting"):
        ui.step(expect_mode="lifting")
    with pytest.raises(ValueError, match="press must be one of"):
        ui.press("jump")


@pytest.mark.slow
def test_the_page_fixture_is_connected_and_its_clicks_reach_the_running_session(reflexviz_page):
    from reflexviz.control.controller import Phase

    page = reflexviz_page
    assert len(page.app.server.get_clients()) == 1  # connected before the test began
    page.click("Reflexive grasp", until=lambda: page.session.frame.phase is Phase.CLOSING)
    page.wait_for_banner("closing")
    page.click("Reset", until=lambda: page.session.frame.phase is Phase.IDLE)
    page.wait_for_banner("idle")
    tick = page.session.frame.tick
    assert page.run_ticks(20).tick >= tick + 20  # the session runs on its own thread: watched, not ticked
