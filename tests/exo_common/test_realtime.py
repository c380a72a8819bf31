"""SCHED_FIFO asked for through EXO_RT_PRIORITY (exo_common.realtime)."""
import os

import pytest

from exo_common.realtime import (
    RT_PRIORITY_ENV,
    fifo_permitted,
    fifo_thread,
    take_rt_priority,
)


def _scheduling(tid=0):
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


def test_without_the_variable_nothing_changes(monkeypatch):
    monkeypatch.delenv(RT_PRIORITY_ENV, raising=False)
    before = os.sched_getscheduler(0)
    assert take_rt_priority() is None
    assert os.sched_getscheduler(0) == before


def test_an_invalid_priority_is_refused_with_the_variable_named(monkeypatch):
    monkeypatch.setenv(RT_PRIORITY_ENV, "0")  # SCHED_FIFO priorities are 1-99
    reason = take_rt_priority()
    assert reason.startswith(f"{RT_PRIORITY_ENV}=0: SCHED_FIFO refused")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_the_permission_probe_leaves_the_scheduling_as_it_was():
    before = _scheduling()
    fifo_permitted(50)
    assert _scheduling() == before


def test_fifo_thread_with_priority_0_changes_nothing():
    before = _scheduling()
    with fifo_thread(0):
        assert _scheduling() == before
    assert _scheduling() == before


@pytest.mark.skipif(not fifo_permitted(7), reason="SCHED_FIFO is not permitted here")
def test_fifo_thread_sets_the_priority_and_restores_the_scheduling_after():
    before = _scheduling()
    with fifo_thread(7):
        assert _scheduling() == \
            (os.SCHED_FIFO, 7)
    assert _scheduling() == before


@pytest.mark.skipif(not fifo_permitted(7), reason="SCHED_FIFO is not permitted here")
def test_fifo_thread_restores_the_scheduling_when_the_block_raises():
    before = _scheduling()
    with pytest.raises(RuntimeError), fifo_thread(7):
        raise RuntimeError("failed inside")
    assert _scheduling() == before


@pytest.mark.skipif(not fifo_permitted(7), reason="SCHED_FIFO is not permitted here")
def test_threads_started_in_a_fifo_block_get_normal_scheduling_back():
    import threading

    started, stop, seen = threading.Event(), threading.Event(), {}

    def worker():
        seen["tid"] = threading.get_native_id()
        seen["inside"] = _scheduling()
        started.set()
        stop.wait(5.0)

    before = _scheduling()
    with fifo_thread(7):
        thread = threading.Thread(target=worker)
        thread.start()
        started.wait(5.0)
    try:
        assert seen["inside"] == (os.SCHED_FIFO, 7)  # it inherited the block's policy
        assert _scheduling(seen["tid"]) == before  # and lost it on the way out
    finally:
        stop.set()
        thread.join()
