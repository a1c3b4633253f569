"""Test-wide environment: DDS on loopback, a domain id of this run's own, bounded ROS helpers."""
from __future__ import annotations

import os
import time
from typing import Callable, Iterator

import pytest

# The test kit (also the pytest11 entry point of dvsa_bringup; named as its module, so never twice).
pytest_plugins = ("dvsa_bringup.testing",)

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# A domain of this run's own so parallel runs on one host never cross-talk (valid ids: 0..101).
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))
DOMAIN_ID = int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture
def ros_context(dvsa_ros_context: object) -> object:
    """An initialised rclpy Context on this run's domain (the kit's fixture), shut down afterwards."""
    return dvsa_ros_context


def spin_until(executor, condition: Callable[[], bool], timeout: float, slice_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` wall seconds pass; never unbounded."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=slice_s)
    return condition()
