"""ROS domain leases: one run per domain on a host."""
import pytest

from exo_bringup import domain
from exo_bringup.domain import DomainError, lease_domain


def test_two_leases_get_different_domains():
    first, second = lease_domain({}), lease_domain({})
    try:
        assert first.domain_id != second.domain_id
    finally:
        first.release()
        second.release()


def test_a_domain_from_the_environment_is_locked_too():
    first = lease_domain({})
    try:
        with pytest.raises(DomainError, match="in use by another exo run"):
            lease_domain({"ROS_DOMAIN_ID": str(first.domain_id)})
    finally:
        first.release()
    again = lease_domain({"ROS_DOMAIN_ID": str(first.domain_id)})
    assert again.domain_id == first.domain_id
    again.release()


@pytest.mark.parametrize("value", ["abc", "-1", "400"])
def test_an_invalid_domain_is_refused(value):
    with pytest.raises(DomainError, match="ROS_DOMAIN_ID"):
        lease_domain({"ROS_DOMAIN_ID": value})


def test_a_lock_directory_that_cannot_be_used_is_a_one_line_error(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("")
    monkeypatch.setattr(domain, "LOCK_DIR", blocker / "locks")
    with pytest.raises(DomainError, match="cannot use the domain lock directory .*locks: "
                                          "Not a directory"):
        lease_domain({})
