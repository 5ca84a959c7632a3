"""Chromium opens ``serve --processes 2`` served by the helper alone: while the first process
is held, the page, its assets, the websocket and the tab's session all come from the helper,
and the arm is drawn and solved (the first readout). (The first process serves whole tabs
too: tests/app/test_processes.py.)"""

from __future__ import annotations

import pytest

from tests.app.test_processes import Served, hold

from .conftest import open_playground

pytestmark = pytest.mark.browser


def test_chromium_gets_the_whole_page_from_the_helper(page):
    s = Served()
    try:
        hold(s.proc.pid)
        open_playground(page, s.port)
        assert page.inner_text("#ro-status") == "converged"
        assert page.inner_text("#ro-target").startswith("(")
    finally:
        s.stop()
