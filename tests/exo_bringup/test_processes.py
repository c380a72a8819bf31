"""How a run handles SIGINT and SIGTERM (exo_bringup.processes.StopSignals), without a graph."""
import signal

import pytest

from exo_bringup.processes import StopSignals


@pytest.fixture(autouse=True)
def _handlers_restored():
    """Each test starts with Python's handlers as in a terminal (a suite started in the
    background of a script inherits SIGINT ignored), and leaves them as they were."""
    saved = {signum: signal.getsignal(signum) for signum in StopSignals.SIGNALS}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_run_is_raised_where_the_run_checks(signum):
    reached = False
    with pytest.raises(KeyboardInterrupt, match=signal.Signals(signum).name):
        with StopSignals() as stop:
            signal.raise_signal(signum)  # recorded: nothing is raised here
            reached = True
            stop.check()
    assert reached


def test_a_signal_not_checked_is_raised_on_leaving():
    with pytest.raises(KeyboardInterrupt, match="SIGINT"):
        with StopSignals():
            signal.raise_signal(signal.SIGINT)


def test_only_the_first_signal_counts_and_a_second_does_not_interrupt():
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with StopSignals():
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGINT)


def test_an_error_on_its_way_is_not_replaced_by_the_signal():
    with pytest.raises(LookupError):
        with StopSignals():
            signal.raise_signal(signal.SIGINT)
            raise LookupError("the run failed")


def test_the_handlers_are_restored():
    before = {signum: signal.getsignal(signum) for signum in StopSignals.SIGNALS}
    with StopSignals():
        assert signal.getsignal(signal.SIGINT) != before[signal.SIGINT]
    assert {signum: signal.getsignal(signum) for signum in StopSignals.SIGNALS} == before


def test_an_ignored_sigint_stays_ignored():
    """A background job of a script inherits SIGINT ignored, so that Ctrl-C in the terminal
    leaves it alone; a run started so ignores it too."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with StopSignals() as stop:
        signal.raise_signal(signal.SIGINT)
        assert stop.received is None
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
