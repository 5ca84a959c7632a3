"""Fixtures for the app tests: a real Playground on a free loopback port, and fake browsers."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from playground.app.server import Playground

from .wsclient import FakeBrowser


@pytest.fixture
def make_playground() -> Iterator[Callable[..., Playground]]:
    """``make_playground(arm_name="planar2")``: a Playground in this process on 127.0.0.1 with
    an OS-assigned port (``.port``); every one started is stopped after the test."""
    started: list[Playground] = []

    def make(arm_name: str = "planar2", **kwargs) -> Playground:
        app = Playground("127.0.0.1", 0, arm_name, **kwargs)
        started.append(app)
        return app

    yield make
    for app in started:
        app.stop()


@pytest.fixture
def playground(make_playground) -> Playground:
    """A Playground serving the default arm (planar2)."""
    return make_playground()


@pytest.fixture
def browser(playground) -> Iterator[Callable[..., FakeBrowser]]:
    """``browser()`` opens a fake browser tab on ``playground`` (connected, camera sent); all
    are closed after the test. ``browser(app=other)`` connects to another Playground."""
    opened: list[FakeBrowser] = []

    def open_tab(app: Playground | None = None, **kw) -> FakeBrowser:
        b = FakeBrowser((app or playground).port, **kw)
        opened.append(b)
        return b

    yield open_tab
    for b in opened:
        b.close()
