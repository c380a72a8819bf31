"""SCHED_FIFO asked for through EXO_RT_PRIORITY (exo_common.realtime)."""
import os

import pytest

from exo_common.realtime import (
    RT_PRIORITY_ENV,
    fifo_permitted,
    fifo_thread,
    take_rt_priority,
)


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
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    assert isinstance(fifo_permitted(), bool)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_fifo_thread_with_priority_0_changes_nothing():
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with fifo_thread(0):
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")
def test_fifo_thread_sets_the_priority_and_restores_the_scheduling_after():
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with fifo_thread(7):
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == \
            (os.SCHED_FIFO, 7)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
