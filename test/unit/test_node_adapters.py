"""What the nodes delegate, without ROS: the lockstep watch, message conversions, the lined YAML loader."""
from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from dvsa_common.config import Lined, read_yaml
from dvsa_common.errors import ConfigError
from dvsa_control import controller_msgs
from dvsa_sim.errors import DvsaInputError
from dvsa_sim.lockstep import LockstepWatch


def test_a_waiting_state_is_announced_every_period_and_a_long_wait_is_said_once_then_cleared():
    watch = LockstepWatch(announce_period=0.1, timeout=1.0, now=0.0)
    assert watch.check(0.05, 0, at_end=False) == (False, [])  # published 50 ms ago: not yet
    watch.sent(0.1)
    assert watch.check(0.25, 0, at_end=False) == (True, [])  # an announce, still within the timeout
    announce, events = watch.check(1.2, 7_000_000, at_end=False)
    assert announce and watch.timed_out and watch.waits == 1
    assert [e.level for e in events] == ["warning"] and "t = 0.007 s for 1.2 s" in events[0].message
    assert watch.check(1.4, 7_000_000, at_end=False) == (True, [])  # said once per wait
    assert watch.check(5.0, 7_000_000, at_end=True) == (False, [])  # the run's last state: no announce
    events = watch.new_state(5.0, 8_000_000)
    assert not watch.timed_out and [e.level for e in events] == ["info"] and "0.008 s" in events[0].message


def test_a_joint_state_becomes_q_in_joint_order_and_bad_efforts_only_drop_the_applied_torques():
    msg = NS(header=NS(stamp=NS(sec=2, nanosec=5)), name=["load", "motor"], position=[0.2, 0.1],
             velocity=[2.0, 1.0], effort=[math.nan, 3.0])
    stamp_ns, q, applied = controller_msgs.joint_state(msg)
    assert stamp_ns == 2_000_000_005 and q.tolist() == [0.1, 1.0, 0.2, 2.0] and applied is None
    msg.velocity = [1.0]
    with pytest.raises(DvsaInputError, match="joint_states velocity"):
        controller_msgs.joint_state(msg)


def test_the_lined_loader_knows_every_key_line_and_names_the_file_and_line_of_a_syntax_error(tmp_path):
    path = tmp_path / "f.yaml"
    path.write_text("a: 1\nb:\n  c: [1, 2]\n  d: {e: 3}\n")
    data = read_yaml(path, lined=True)
    assert isinstance(data, Lined) and data.lines == {"a": 1, "b": 2} and data["b"].line_of("d") == 4
    assert data["b"].line_of("missing") == 3 and data == {"a": 1, "b": {"c": [1, 2], "d": {"e": 3}}}
    assert type(read_yaml(path)) is dict  # the plain loader by default
    path.write_text("a: {b: 1\n")
    with pytest.raises(ConfigError, match=r"f.yaml line 2: invalid YAML"):
        read_yaml(path, lined=True)
    with pytest.raises(ConfigError, match=r"cannot read study file .*nope.yaml"):
        read_yaml(tmp_path / "nope.yaml", what="study file")


def test_an_identification_result_carries_the_outcome_and_the_newest_stamp():
    from dvsa_ident.experiment import METHODS, failed, plan_experiments
    from dvsa_ident.identifier_msgs import FLOAT_FIELDS, fill_result

    exp = plan_experiments(["motor"], [3], [0.1])[0]
    outcome = failed(exp, "no ringdown", 4.0, 7.16)[0]
    msg = NS(header=NS(stamp=NS(sec=0, nanosec=0)), **{k: None for k in FLOAT_FIELDS[:-1]})  # an older interface
    fill_result(msg, outcome, 1_500_000_000)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert (msg.side, msg.bits, msg.method, msg.success) == ("motor", 3, METHODS[0], False)
    assert msg.message.endswith(": no ringdown") and msg.k_eq == pytest.approx(3 * 7.16) and np.isnan(msg.inertia)
    assert not hasattr(msg, FLOAT_FIELDS[-1])
