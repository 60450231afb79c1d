"""Shared pytest fixtures (rclpy is imported only by the tests that use ROS)."""
from __future__ import annotations

from typing import Iterator

import pytest



@pytest.fixture
def ros_domain() -> int:
    """A ROS domain id of this test's own."""
    from ros_harness import next_domain_id

    return next_domain_id()


@pytest.fixture
def ros_client(ros_domain: int) -> Iterator["TestClient"]:
    """An rclpy client node on the test's domain, closed after the test."""
    from ros_harness import TestClient

    client = TestClient(ros_domain)
    try:
        yield client
    finally:
        client.close()
