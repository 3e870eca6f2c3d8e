"""The studio in headless chromium (WebGL in software; ``tests/browser.py``): the fit it shows keeps
its quality lines and measurement table, after Stop and after another scan was loaded and this one
again, and the stages' line says when a registration was stopped. Waits are on the app's state or
the page, never on time. Skipped, saying why, without a browser."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from browser import chromium_missing, wait_for

from goatlab.model import DEFAULT_MODEL_PATH

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data" / "synth"
pytestmark = pytest.mark.skipif(chromium_missing() is not None, reason=f"no headless browser: {chromium_missing()}")


def _page_shows(page, *needles: str) -> bool:
    text = page.inner_text("body")
    return all(n in text for n in needles)


def _shows_its_fit(app, page) -> bool:
    """The panel (the app's and the page's) gives the fit's quality lines and measurement table."""
    result = app.gui.result.content
    return "**Quality:" in result and "measure (cm)" in result and _page_shows(page, "Quality:", "chest girth")


def test_the_fit_shown_keeps_its_figures_after_stop_and_after_another_scan(browser, gui, tmp_path) -> None:
    """Checks that the figures go with the fit shown: a finished fit's quality lines and measurement
    table stay after Stop (they were replaced by "Loaded ... points"), the stages' line says "Stopped"
    there (it stayed at "detail 80/200"), and the fit comes back with its figures when its scan is
    loaded again after another (no goat and "Loaded" before)."""
    from goatlab.ui.studio import StudioApp

    data = tmp_path / "synth"
    shutil.copytree(SAMPLE, data, ignore=shutil.ignore_patterns("views"))
    app = StudioApp(gui.server, data, DEFAULT_MODEL_PATH, tmp_path / "fits")
    for i in range(len(app.stages)):
        app.set_stage(i, max_iters=4)  # as typed into the panel: a quick fit
    page, _ = gui.open()
    browser.dismiss_notifications(page)
    page.get_by_role("button", name="Register", exact=True).click()
    wait_for(lambda: app.fitted is not None and not app.running, 120, "the registration", every=0.2)
    finished = app.fitted
    wait_for(lambda: _shows_its_fit(app, page), 30, "the fit's figures")

    # A longer registration of the same scan, stopped from the page while it runs.
    app.set_stage(len(app.stages) - 1, max_iters=400)
    page.get_by_role("button", name="Register", exact=True).click()
    last = app.stages[-1].name
    wait_for(lambda: f"**{last}**" in app.gui.stage_status.content, 120, f"the {last} stage to run", every=0.1)
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_for(lambda: not app.running, 60, "the stopped registration", every=0.1)
    assert app.fitted is finished and "back to the last finished fit" in app.gui.messages.content
    status = app.gui.stage_status.content
    assert status.startswith("**Stopped.**") and f"{last} stopped at" in status and "/400" in status
    assert f"**{last}**" not in status  # not drawn as running
    wait_for(lambda: _shows_its_fit(app, page) and _page_shows(page, "Stopped."), 30, "the fit's figures after Stop")
    assert "Loaded" not in app.gui.result.content

    # Another scan, then this one again (the Scan list, as chosen in the page).
    first, other = app.gui.scan.options[0], app.gui.scan.options[1]
    app.gui.scan.value = other
    wait_for(lambda: app.gui.result.content.startswith("Loaded") and app.fitted is None, 60, "the other scan")
    app.gui.view.value = "Shape space"  # and the other view, and back
    app.gui.view.value = "Scan and fit"
    app.gui.scan.value = first
    wait_for(lambda: app.fitted is finished, 60, "the first scan with its fit")
    assert not app.gui.accept.disabled and not app.gui.show_scan.value  # its heat map shows; it can be accepted
    wait_for(lambda: _shows_its_fit(app, page), 30, "the fit's figures again")
