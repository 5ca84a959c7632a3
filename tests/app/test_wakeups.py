"""The worker's pushes wake viser's sender thread-safely (issue: ``deque mutated during
iteration``, lost updates): see :func:`playground.app.viser_seam.hand_wakeups_to_loop`."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from playground.app.viser_seam import LoopEvent, hand_wakeups_to_loop, send_now

from .test_server import shows_target
from .wsclient import FakeBrowser

TABS = 4
DRAGS_PER_TAB = 150
SETS_FROM_THREAD = 20_000


@pytest.fixture
def loop_and_buffer():
    """An event loop running on a thread of its own, and a viser message buffer made on it
    with its wake-ups handed to the loop (as the server's are)."""
    from viser.infra._async_message_buffer import AsyncMessageBuffer

    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    try:
        async def make() -> AsyncMessageBuffer:
            return AsyncMessageBuffer(loop, persistent_messages=False)

        buf = asyncio.run_coroutine_threadsafe(make(), loop).result(5.0)
        hand_wakeups_to_loop(buf)
        yield loop, buf
    finally:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        loop.close()


def test_every_buffer_wakes_through_the_loop(playground, browser):
    """The seam: the server's broadcast buffer and each tab's own buffer wake through a
    LoopEvent. Fails if viser builds its buffers anew elsewhere (an upgrade moved them)."""
    b = browser()
    b.wait_readout(what="the first readout")
    server = playground.server._websock_server
    assert isinstance(server.get_message_buffer().message_event, LoopEvent)
    states = dict(server._client_state_from_id)
    assert len(states) == 1
    for state in states.values():
        assert isinstance(state.message_buffer.message_event, LoopEvent)


def test_a_set_from_another_thread_runs_on_the_loop():
    """Handed off (not relayed by viser): set() off the loop changes nothing until the loop
    runs it, and a waiter parked before
    the event became a LoopEvent still wakes; thousands of sets from a thread while the loop
    waits and clears raise nothing and the last one is seen."""
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    try:
        class Buffer:            # what hand_wakeups_to_loop reads of viser's buffer
            event_loop = loop
            message_event = asyncio.Event()
            flush_event = asyncio.Event()
            atomic_counter = 0
            buffer_lock = threading.Lock()

        buf = Buffer()
        parked = asyncio.run_coroutine_threadsafe(asyncio.wait_for(
            buf.message_event.wait(), 10.0), loop)
        deadline = time.monotonic() + 10.0
        while not buf.message_event._waiters and time.monotonic() < deadline:
            time.sleep(0.001)
        assert buf.message_event._waiters, "the waiter never parked"
        hand_wakeups_to_loop(buf, relayed=False)
        event = buf.message_event
        assert isinstance(event, LoopEvent)
        blocker = threading.Event()
        loop.call_soon_threadsafe(blocker.wait, 10.0)   # hold the loop: set() must wait too
        event.set()
        assert not event.is_set(), "set() from another thread touched the event off its loop"
        blocker.set()
        assert parked.result(10.0) is True

        woken = 0

        async def waiter(stop: threading.Event) -> int:
            nonlocal woken
            while not stop.is_set():
                try:
                    await asyncio.wait_for(event.wait(), 0.05)
                except asyncio.TimeoutError:
                    continue
                event.clear()
                woken += 1
            return woken

        stop = threading.Event()
        task = asyncio.run_coroutine_threadsafe(waiter(stop), loop)
        for _ in range(SETS_FROM_THREAD):
            event.set()
        asyncio.run_coroutine_threadsafe(asyncio.sleep(0), loop).result(5.0)
        stop.set()
        assert task.result(10.0) >= 1
        assert not event._handoff, "a hand-off to the loop was never run"
    finally:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        loop.close()


def test_many_drags_from_several_tabs_are_all_answered(playground, capfd):
    """Several tabs drag at once, each waiting for the readout of every drag it sends: every
    drag is answered, and the server logs no traceback (no "deque mutated")."""
    failures: list[str] = []

    def tab(k: int) -> None:
        try:
            with FakeBrowser(playground.port) as b:
                b.c.keep_log = False
                b.wait_readout(what="the first readout", timeout=30.0)
                for i in range(DRAGS_PER_TAB):
                    # Apart from the last one and inside planar2's reach (0.2 to 0.6 m).
                    target = (0.25 + 0.002 * i + 0.02 * k, 0.15 + 0.001 * (i % 2), 0.0)
                    b.drag(target)
                    b.wait_readout(shows_target(target, 2), timeout=30.0,
                                   what=f"tab {k}, drag {i}: a readout of {target}")
        except Exception as exc:   # reported below, with every other tab's
            failures.append(f"tab {k}: {exc}")

    threads = [threading.Thread(target=tab, args=(k,)) for k in range(TABS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300.0)
    err = capfd.readouterr().err
    assert not failures, "\n".join(failures)
    assert "deque mutated" not in err
    assert "Traceback" not in err, err[-3000:]
    assert playground.worker.errors == 0


def test_viser_relays_every_push_from_another_thread_to_the_loop(loop_and_buffer):
    """What a relayed LoopEvent relies on: a push from another thread, alone or inside an
    atomic block, wakes a sender parked on the buffer's event even though the event itself
    ignores set() off the loop. Fails if viser stops handing its wake-ups to the loop."""
    from viser import _messages

    loop, buf = loop_and_buffer
    event = buf.message_event
    assert isinstance(event, LoopEvent) and event._relayed

    def wake_by(push) -> None:
        async def clear() -> None:
            event.clear()
        asyncio.run_coroutine_threadsafe(clear(), loop).result(5.0)
        parked = asyncio.run_coroutine_threadsafe(asyncio.wait_for(event.wait(), 10.0),
                                                  loop)
        deadline = time.monotonic() + 10.0
        while not event._waiters and time.monotonic() < deadline:
            time.sleep(0.001)
        assert event._waiters, "the waiter never parked"
        push()
        assert parked.result(10.0) is True

    message = _messages.SetSceneNodeVisibilityMessage(name="/x", visible=True)
    wake_by(lambda: buf.push(message))

    def atomic_push() -> None:
        buf.atomic_start()
        buf.push(_messages.SetSceneNodeVisibilityMessage(name="/y", visible=False))
        buf.atomic_end()

    wake_by(atomic_push)


def test_send_now_holds_the_window_then_wakes_the_sender_once(loop_and_buffer):
    """send_now(): inside, the window is held (as in viser's atomic()); at the end a single
    call_soon_threadsafe sets both the message and the flush event, on the loop."""
    from types import SimpleNamespace

    from viser import _messages

    loop, buf = loop_and_buffer
    client = SimpleNamespace(_websock_connection=SimpleNamespace(
        get_message_buffer=lambda: buf))
    handed: list = []
    real = loop.call_soon_threadsafe

    def counting(cb, *args, **kw):
        handed.append(cb)
        return real(cb, *args, **kw)

    loop.call_soon_threadsafe = counting
    with send_now(client):
        with send_now(client):     # nested, as viser's atomic() may be
            buf.push(_messages.SetSceneNodeVisibilityMessage(name="/x", visible=True))
        assert buf.atomic_counter == 1
    assert buf.atomic_counter == 0
    del loop.call_soon_threadsafe
    asyncio.run_coroutine_threadsafe(asyncio.sleep(0), loop).result(5.0)
    assert buf.message_event.is_set() and buf.flush_event.is_set()
    assert len(handed) == 2, f"expected one wake-up per block, got {handed}"
