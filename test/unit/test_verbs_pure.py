"""The shell verbs' pure part: their arguments, the reference they send, how answers read (no graph)."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace as NS

import pytest

from dvsa_bringup import verbs
from dvsa_bringup.bag import BagInfo, TopicInfo
from dvsa_bringup.shell import is_verb


def test_switches_are_bits_at_times_absolute_or_from_now():
    assert verbs.schedule(["7@2.5", "3@4"]) == ([2.5, 4.0], [7, 3])
    assert verbs.schedule(["7@0.5"], now=100.0) == ([100.5], [7])
    # Order and range are the clutch manager's to refuse (its reason is printed): kept as given.
    assert verbs.schedule(["3@2", "5@1", "9@3"]) == ([2.0, 1.0, 3.0], [3, 5, 9])


def test_relative_switches_count_from_the_clock_the_clutch_manager_reads():
    assert verbs.graph_now(12.5, 1_797_355_733.0) == 12.5  # lockstep: the plant's /clock
    assert verbs.graph_now(1_797_355_732.1, 1_797_355_733.0) == 1_797_355_733.0  # realtime: the system clock


@pytest.mark.parametrize("bad", ["7", "x@1", "7@", "@1", "7@1s", "300@1"])
def test_a_malformed_switch_is_a_usage_error(bad):
    with pytest.raises(verbs.VerbUsageError, match="BITS@TIME") as info:
        verbs.parse_switch(bad)
    assert info.value.code == verbs.EXIT_USAGE


def test_move_to_is_one_point_from_the_measured_state_in_radians():
    traj = verbs.move_to(5.0, -2.0, 1.5)
    (point,) = traj.points
    assert traj.joint_names == ("motor", "load") and traj.header.stamp == verbs.Stamp(0, 0)
    assert point.positions == pytest.approx((math.radians(5.0), math.radians(-2.0)))
    assert point.time_from_start == verbs.Stamp(1, 500_000_000)
    assert traj.check().duration == 1.5
    assert traj.describe() == ("motor 5.000 deg, load -2.000 deg in 1.5 s (a cubic from the measured state), "
                               "from the next joint state")
    with pytest.raises(verbs.VerbUsageError, match="must be > 0 s"):
        verbs.move_to(1.0, 1.0, 0.0)


def test_a_yaml_trajectory_reads_as_ros2_topic_pub_takes_it():
    traj = verbs.trajectory_text(
        "header: {stamp: {sec: 12, nanosec: 5}}\njoint_names: [load, motor]\npoints:\n"
        "  - {positions: [0.1, 0.2], time_from_start: {sec: 1}}\n"
        "  - {positions: [0.0, 0.0], velocities: [0, 0], time_from_start: 2.25}\n", "t.yaml")
    assert traj.joint_names == ("load", "motor") and traj.header.stamp == verbs.Stamp(12, 5)
    assert [p.time_from_start.seconds for p in traj.points] == [1.0, 2.25]
    assert traj.check().positions[0].tolist() == [0.2, 0.1]  # the controllers' [motor, load]
    assert traj.describe() == "2 points over 2.25 s, from t = 12.000 s"


@pytest.mark.parametrize("text, message", [
    ("joint_names: [motor, load]\npoint: []\n", "t.yaml: unknown key 'point'; valid: header, joint_names, points"),
    ("points:\n  - {positions: [1, 1], time: 1}\n", "t.yaml: points[0]: unknown key 'time'"),
    ("points:\n  - {positions: [a, 1]}\n", "t.yaml: points[0].positions: expected numbers"),
    ("points:\n  - {positions: [1, 1], time_from_start: {sec: 1.5}}\n", "sec and nanosec must be integers"),
    ("[1, 2", "t.yaml: invalid YAML"),
])
def test_a_malformed_yaml_trajectory_names_the_file_and_key(text, message):
    with pytest.raises(verbs.VerbUsageError) as info:
        verbs.trajectory_text(text, "t.yaml")
    assert message in str(info.value)


def test_a_trajectory_file_names_the_line_of_a_wrong_key(tmp_path):
    path = tmp_path / "move.yaml"
    path.write_text("joint_names: [motor, load]\npoints:\n  - positions: [0.1, 0.1]\n    time: 1\n")
    with pytest.raises(verbs.VerbUsageError) as info:
        verbs.trajectory_file(str(path))
    assert f"{path}: points[0]: unknown key 'time' (line 4); valid: positions," in str(info.value)
    with pytest.raises(verbs.VerbUsageError, match="cannot read reference file"):
        verbs.trajectory_file(str(tmp_path / "none.yaml"))


@pytest.mark.parametrize("names, points, reason", [
    (("motor", "elbow"), ((0.1, 0.1),), "unknown joints ['elbow']"),
    (("motor", "load"), ((0.1,),), "points[0].positions has 1 entries for 2 joint_names"),
    (("motor", "load"), ((math.nan, 0.0),), "must be finite"),
])
def test_a_reference_the_controllers_refuse_is_refused_with_their_reason(names, points, reason):
    traj = verbs.Trajectory(names, tuple(verbs.Point(p, (), verbs.Stamp(1, 0)) for p in points))
    with pytest.raises(verbs.Refused, match="the controllers refuse this reference") as info:
        traj.check()
    assert reason in str(info.value) and info.value.code == verbs.EXIT_REFUSED


def test_stamps_read_as_lockstep_seconds_or_realtime_utc_clock_time():
    assert verbs.format_stamp(12_345_678_901) == "12.346 s"
    assert verbs.format_stamp(1_797_355_733_713_842_870) == "17:28:53.713 UTC"


def _joints(stamp_ns, position, velocity=(0.0, 0.0), effort=(0.0, 0.0), names=("motor", "load")):
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return NS(header=NS(stamp=NS(sec=sec, nanosec=nanosec)), name=list(names), position=list(position),
              velocity=list(velocity), effort=list(effort))


ACT = NS(step=2500, bits=5, k_eq=35.8, deflection=math.radians(0.5), spring_torque=1.25, motor_clamped=False,
         load_clamped=True, watchdog_tripped=False, late_steps=3, skipped_steps=0, rejected_commands=1)


def test_the_state_shows_angles_in_degrees_with_the_desired_values():
    js = _joints(2_500_000_000, (math.radians(1.0), math.radians(2.0)), (math.radians(10.0), 0.0), (0.5, -0.25))
    desired = _joints(2_500_000_000, (math.radians(2.0), math.radians(1.0)), names=("load", "motor"))
    lines = verbs.state_text(js, ACT, desired).splitlines()
    assert lines[0] == "graph time 2.500 s (plant step 2500)"
    assert lines[2].split() == ["motor", "1.000", "10.000", "0.500", "T_in", "1.000"]
    assert lines[3].split() == ["load", "2.000", "0.000", "-0.250", "T_ext", "2.000"]
    assert lines[4] == "bits 5 (101, K_eq 35.8 N*m/rad), deflection 0.500 deg, spring torque 1.250 N*m"
    assert lines[5].startswith("clamped: load; watchdog ok; late steps 3, skipped 0, rejected commands 1")
    assert "no controller/desired received" in verbs.state_text(js, ACT, None)
    row = verbs.state_row(js, ACT, None).split()
    assert row[:7] == ["2.500", "s", "5", "1.000", "nan", "2.000", "nan"] and row[-2:] == ["clamped", "load"]
    assert len(verbs.STATE_HEADER.splitlines()) == 2


def test_diagnostics_show_level_message_and_every_value_per_node():
    text = verbs.diagnostics_text({
        "/dvsa/plant": {"step": "10", "bits": "3", "_level": "1", "_message": "late steps",
                        "_stamp_ns": "2000000000"},
        "/dvsa/lqr_controller": {"kind": "lqr", "_level": "0", "_message": "tracking"}})
    assert text.splitlines() == ["/dvsa/lqr_controller: OK (tracking)", "  kind  lqr",
                                 "/dvsa/plant: WARN (late steps) at 2.000 s", "  step  10", "  bits  3"]


def test_bag_info_reads_as_ros2_bag_info():
    info = BagInfo(Path("b"), (("bag.mcap", 3 * 1024 * 1024),), "mcap", 1_000_000_000, 3_500_000_000,
                   (TopicInfo("/dvsa/joint_states", "sensor_msgs/msg/JointState", 2500),
                    TopicInfo("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 2)))
    lines = verbs.bag_info_text(info).splitlines()
    assert lines[:3] == ["Files:             bag.mcap", "Bag size:          3.0 MiB", "Storage id:        mcap"]
    assert "Duration:          2.500000000s" in lines and "Messages:          2502" in lines
    assert lines[-2] == ("Topic information: Topic: /dvsa/joint_states | Type: sensor_msgs/msg/JointState | "
                         "Count: 2500 | Serialization Format: cdr")
    cut = BagInfo(Path("b"), (), "mcap", 0, 0, (), complete=False, reasons=("metadata.yaml missing",))
    assert verbs.bag_info_text(cut).splitlines()[-1] == "Closed:            no: metadata.yaml missing"


@pytest.mark.parametrize("argv, verb", [
    (["state"], True), (["--runs", "r", "record"], True), (["--runs=r", "bag", "info", "b"], True),
    (["up"], False), (["--help"], False), ([], False), (["--runs", "r", "scenario", "smoke"], False)])
def test_the_console_script_sends_verbs_down_the_light_path(argv, verb):
    assert is_verb(argv) is verb


@pytest.mark.parametrize("argv, message", [
    (["stiffness", "set", "300"], "bits 300: must be 0..7"),
    (["stiffness", "schedule", "7@soon"], "switch '7@soon': expected BITS@TIME"),
    (["reference", "--to", "1", "1"], "--to needs --over S"),
    (["reference", "--to", "1", "1", "--over", "-1"], "--over -1: must be > 0 s"),
    (["state", "--follow", "--rate", "0"], "--rate 0: must be > 0 Hz"),
    (["clamp", "motor", "--timeout", "0"], "--timeout 0: must be > 0 s"),
    (["bag", "info", "no/such/bag"], "does not exist"),
])
def test_bad_arguments_exit_2_before_anything_waits_for_a_graph(argv, message, capsys):
    from dvsa_bringup import shell

    assert shell.main(argv) == verbs.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith(f"dvsa {argv[0]}") and message in err, err


def test_a_reference_the_controllers_would_refuse_is_not_sent(tmp_path, capsys):
    from dvsa_bringup import shell

    bad = tmp_path / "bad.yaml"
    bad.write_text("joint_names: [motor, elbow]\npoints:\n  - {positions: [0.1, 0.1], time_from_start: 1.0}\n")
    assert shell.main(["reference", str(bad)]) == verbs.EXIT_REFUSED
    assert ("dvsa reference: refused: the controllers refuse this reference: unknown joints ['elbow']: only "
            "['motor', 'load'] exist; not sent") in capsys.readouterr().err
