"""The private rclpy API exo-adrc uses is there, and its absence is reported clearly."""
from types import SimpleNamespace

import pytest

from exo_common import rclpy_private
from exo_common.errors import ExoError
from exo_common.rclpy_private import PrivateApiMissing, check, missing_names


def test_the_installed_rclpy_has_every_private_name_exo_adrc_uses():
    """Fails, if rclpy changed, with the names missing and the rclpy version they were
    written for (the module to port is exo_common/rclpy_private.py)."""
    try:
        rclpy_private.implementation()
    except PrivateApiMissing as err:
        pytest.fail(str(err))


def _c_module(without: str | None = None):
    """A stand-in for rclpy's C module with every name used, but ``without``."""
    classes = {}
    for name in rclpy_private.C_MODULE_NAMES:
        owner, _, attribute = name.rpartition(".")
        if owner:
            classes.setdefault(owner, {})[attribute] = lambda *args: None
        else:
            classes.setdefault(attribute, {})
    if without is not None:
        owner, _, attribute = without.rpartition(".")
        del (classes[owner] if owner else classes)[attribute]
    return SimpleNamespace(**{name: type(name, (), body) for name, body in classes.items()})


def test_a_complete_stand_in_passes():
    assert missing_names(_c_module()) == []


def test_a_missing_method_is_named_with_the_rclpy_version_it_was_written_for():
    with pytest.raises(PrivateApiMissing) as caught:
        check(_c_module("Subscription.take_message"))
    message = str(caught.value)
    assert "written for rclpy 7.1.6 (ros-jazzy-rclpy==7.1.6)" in message
    assert "lacks _rclpy.Subscription.take_message:" in message
    assert isinstance(caught.value, ExoError) and isinstance(caught.value, ImportError)


def test_a_missing_class_is_named_once_not_with_each_of_its_methods():
    assert missing_names(_c_module("WaitSet")) == ["_rclpy.WaitSet"]
