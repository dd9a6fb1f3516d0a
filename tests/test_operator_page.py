"""The live operator page (``--serve``) in a real headless browser, on real runs.

Each test runs ``smajoint`` as a process (a simulated run, or ``hil --emulate``: the real firmware
in simavr) and drives the page in Debian's chromium through playwright. They synchronise on what
the page shows (locators' auto-wait, ``wait_for_function``) and on the process's exit, never on a
sleep; they assert order and completeness of the samples, never a latency.

``SMAJOINT_WRITE_SCREENSHOT=docs/operator-page.png`` makes the emulated-board test write the docs'
screenshot; without it no test writes into the tree.
"""
from __future__ import annotations

import json
import os

import pytest
from browser_support import ROOT, Served, launch

pytestmark = [pytest.mark.browser, pytest.mark.slow]
WAIT_MS = 120_000  # a generous bound for the page's auto-waits on a loaded machine (not a measurement)

FITTED_TOML = '[wire]\nmax_recoverable_strain = 0.02\n'  # the nominal twin, as a fitted file would give it


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture
def expect():
    from playwright.sync_api import expect

    expect.set_options(timeout=WAIT_MS)
    return expect


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1100, "height": 900})
    page.set_default_timeout(WAIT_MS)
    page.goto(url)
    return page


def samples(page) -> dict:
    return page.evaluate("({rows: smajoint.rows, gaps: smajoint.gaps, outOfOrder: smajoint.outOfOrder, "
                         "lastSeq: smajoint.lastSeq})")


def summary(out):
    return json.loads((out / "summary.json").read_text())


def test_the_page_loads_and_plots_a_simulated_run(browser, expect, tmp_path):
    out = tmp_path / "run"
    run = Served("step", "--duration", "4", "--out", str(out), "--no-figure")
    try:
        page = open_page(browser, run.url)
        expect(page.locator("#state")).to_have_text("live")
        expect(page.locator("#run-name")).to_have_text("step")
        # the plot's sample count grows as rows come: the page draws what the run sends
        page.wait_for_function("Number(document.querySelector('#plot-angle').dataset.samples) > 50")
        expect(page.locator("#state")).to_have_text("finished")
        s = samples(page)
        assert run.wait() == 0, run.stderr
    finally:
        run.kill()
    # a tab that opens late gets the last rows first, then the live ones: in order, none missing
    assert s["gaps"] == 0 and s["outOfOrder"] == 0, s
    assert s["lastSeq"] == 400, s  # 4 s at 10 ms: ticks 0..400, the last one among them
    rows = sum(1 for _ in (out / "step.csv").open()) - 1
    assert rows == 401
    assert summary(out)["meta"]["operator"] == []  # nobody acted


@pytest.mark.avr
def test_an_emulated_board_run_plots_and_the_stop_zeroes_its_duties(browser, expect, tmp_path):
    out = tmp_path / "hil"
    fitted = tmp_path / "fitted.toml"
    fitted.write_text(FITTED_TOML)
    run = Served("hil", "--emulate", "step", "--duration", "60", "--shadow", str(fitted),
                 "--shadow-level-deg", "0.5", "--out", str(out), "--no-figure")
    try:
        page = open_page(browser, run.url)
        expect(page.locator("#state")).to_have_text("live")
        # samples from the board, with the shadow twin's prediction beside them
        page.wait_for_function("smajoint.rows > 150 && smajoint.last.duty_left > 0 "
                               "&& smajoint.last.theta_shadow_deg !== undefined")
        page.click("#take")
        expect(page.locator("#role")).to_have_text("you control this run")
        shot = os.environ.get("SMAJOINT_WRITE_SCREENSHOT")
        if shot:
            page.wait_for_function("smajoint.rows > 300")
            page.screenshot(path=str(ROOT / shot), timeout=WAIT_MS)
        page.click("#stop")
        expect(page.locator("#state")).to_have_text("stopped")
        s = samples(page)
        code = run.wait()
    finally:
        run.kill()
    assert code == 130, run.stderr  # ended as on Ctrl-C
    assert "interrupted (operator)" in run.stderr
    # the emulated UNO's pins after the stop (the harness reports them at exit): both duties 0
    exit_line = next(line for line in run.stderr_lines if "emulated UNO at exit" in line)
    assert "D9 duty 0," in exit_line and "D10 duty 0," in exit_line, exit_line
    data = summary(out)
    assert data["interrupted"] and data["stopped_by"] == "operator"
    stops = [a for a in data["meta"]["operator"] if a["action"] == "stop"]
    assert len(stops) == 1 and stops[0]["who"].startswith("tab 1") and stops[0]["result"].startswith("applied")
    # the run's CSV ends at the tick the stop was applied at; the board applied duty before it
    header, *rows = (out / "step.csv").read_text().splitlines()
    t = [float(r.split(",")[header.split(",").index("time_s")]) for r in rows]
    assert t[-1] < stops[0]["t_s"] and t[-1] < 59.0
    assert s["gaps"] == 0 and s["outOfOrder"] == 0, s


def test_gains_out_of_bounds_are_refused_and_the_set_point_moves(browser, expect, tmp_path):
    out = tmp_path / "run"
    run = Served("step", "--duration", "30", "--out", str(out), "--no-figure")
    try:
        page = open_page(browser, run.url)
        page.click("#take")
        expect(page.locator("#role")).to_have_text("you control this run")
        expect(page.locator("#gain-kp")).to_have_value("0.125")  # the step experiment's PI (Section 4.3)
        page.fill("#gain-kp", "500")
        page.click("#apply-gains")
        expect(page.locator("#message")).to_have_text("gains refused: 'kp' = 500 is outside [0, 100]")
        page.fill("#gain-kp", "0.3")
        page.click("#apply-gains")
        expect(page.locator("#message")).to_have_text("gains: sent to the run")
        page.fill("#setpoint", "-12")
        page.click("#apply-setpoint")
        page.wait_for_function("smajoint.last.theta_ref_deg === -12")
        page.click("#stop")
        expect(page.locator("#state")).to_have_text("stopped")
        assert run.wait() == 130, run.stderr
    finally:
        run.kill()
    log = summary(out)["meta"]["operator"]
    by_action = {}
    for entry in log:
        by_action.setdefault(entry["action"], []).append(entry)
    refused, applied = by_action["gains"]
    assert refused["value"]["kp"] == 500 and refused["result"].startswith("refused: 'kp' = 500 is outside")
    assert applied["value"]["kp"] == 0.3 and applied["result"] == "applied"
    assert by_action["setpoint"][0]["value"] == -12
    # the recorded reference is the operator's from the tick the set-point was applied at
    header, *rows = (out / "step.csv").read_text().splitlines()
    cols = header.split(",")
    t_set = by_action["setpoint"][0]["t_s"]
    after = [r.split(",") for r in rows if float(r.split(",")[cols.index("time_s")]) >= t_set]
    assert after and all(float(r[cols.index("theta_ref_deg")]) == -12 for r in after)


def test_a_second_tab_cannot_control_and_a_closed_tab_does_not_stop_the_run(browser, expect, tmp_path):
    out = tmp_path / "run"
    run = Served("step", "--duration", "8", "--out", str(out), "--no-figure")
    try:
        first = open_page(browser, run.url)
        first.click("#take")
        expect(first.locator("#role")).to_have_text("you control this run")
        second = open_page(browser, run.url)
        expect(second.locator("#role")).to_contain_text("watching (read-only)")
        expect(second.locator("#stop")).to_be_disabled()
        expect(second.locator("#take")).to_be_disabled()
        # a command sent anyway (past the disabled button) is refused by the server
        second.evaluate("send({type: 'stop'})")
        expect(second.locator("#message")).to_contain_text("stop refused: this tab watches only")
        first.close()  # the controlling tab goes away: control is free again, the run goes on
        expect(second.locator("#role")).to_have_text("watching: nobody controls this run")
        second.click("#take")
        expect(second.locator("#role")).to_have_text("you control this run")
        second.close()
        assert run.wait() == 0, run.stderr
    finally:
        run.kill()
    data = summary(out)
    assert not data["interrupted"]
    actions = [(a["action"], a["who"].split(" (")[0]) for a in data["meta"]["operator"]]
    assert actions[:2] == [("take", "tab 1"), ("stop", "tab 2")]
    assert ("release", "tab 1") in actions and ("take", "tab 2") in actions
    assert data["meta"]["operator"][1]["result"].startswith("refused")
