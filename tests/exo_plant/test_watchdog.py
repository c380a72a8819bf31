"""The realtime plant's command watchdog (pure core, no ROS)."""
from exo_plant.watchdog import CommandWatchdog


def test_the_watchdog_passes_a_fresh_command():
    assert CommandWatchdog(0.02, 0.001).verdict(1.000, 0.999, 1000, 999) is None


def test_the_watchdog_cuts_the_torque_after_the_timeout_without_a_command():
    watchdog = CommandWatchdog(0.02, 0.001)
    assert watchdog.verdict(1.0199, 1.000, 1020, 1019) is None
    assert watchdog.verdict(1.0201, 1.000, 1020, 1019) == "silent"


def test_the_watchdog_cuts_the_torque_for_a_controller_that_answers_too_late():
    watchdog = CommandWatchdog(0.02, 0.001)
    assert watchdog.verdict(1.000, 0.9999, 1000, 980) is None      # 20 samples behind
    assert watchdog.verdict(1.000, 0.9999, 1000, 979) == "lagging"


def test_a_command_exactly_the_timeout_old_still_passes():
    """Silent means older than the timeout ("more than timeout"); times in binary fractions
    so that 1.25 - 1.0 is exactly the timeout 0.25."""
    watchdog = CommandWatchdog(0.25, 0.125)
    assert watchdog.verdict(1.25, 1.0, 10, 9) is None
    assert watchdog.verdict(1.25, 0.9990234375, 10, 9) == "silent"


def test_an_answer_exactly_the_timeout_behind_still_passes():
    watchdog = CommandWatchdog(0.25, 0.125)
    assert watchdog.verdict(1.25, 1.25, 10, 8) is None     # 2 samples = 0.25 s behind
    assert watchdog.verdict(1.25, 1.25, 10, 7) == "lagging"
