"""Chromium opens ``serve --processes 2`` served by either process alone: while the other
is held, the page, its assets, the websocket and the tab's session all come from one process,
and the arm is drawn and solved (the first readout)."""

from __future__ import annotations

import pytest

from tests.app.test_processes import Served, hold

from .conftest import open_playground

pytestmark = pytest.mark.browser


@pytest.mark.parametrize("held", ["first", "helper"])
def test_chromium_gets_the_whole_page_from_one_process(page, held):
    s = Served()
    try:
        hold(s.proc.pid if held == "first" else s.helper)
        open_playground(page, s.port)
        assert page.inner_text("#ro-status") == "converged"
        assert page.inner_text("#ro-target").startswith("(")
    finally:
        s.stop()
