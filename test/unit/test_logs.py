"""Node warnings reach the console: parsed from the log lines, prefixed, throttled."""
import io

from dvsa_bringup.logs import LogForwarder, Throttle, warnings_in

LOG = """[INFO] [1.0] [dvsa.plant]: realtime plant, dt 1 ms
[WARN] [2.0] [dvsa.plant]: watchdog: newest command is 51.0 ms old (> command_timeout 50 ms): applying zero torque
[ERROR] [3.0] [dvsa.identifier]: run 1 aborted
"""


def test_only_warn_and_above_are_taken():
    assert [lvl for lvl, _ in warnings_in(LOG)] == ["WARN", "ERROR"]


def test_a_repeating_warning_is_shown_once_per_period_with_the_count_held_back():
    t = Throttle(period=2.0)
    first = t.admit("plant", "WARN", "newest command is 51.0 ms old", 0.0)
    assert first == "[plant] WARN: newest command is 51.0 ms old"
    assert t.admit("plant", "WARN", "newest command is 52.0 ms old", 0.5) is None  # same shape
    assert t.admit("plant", "WARN", "other", 0.6) is not None  # another message is not held back
    assert t.admit("plant", "WARN", "newest command is 60.0 ms old", 2.1).endswith("(+1 like it)")


def test_the_forwarder_prints_new_warnings_of_a_followed_log(tmp_path):
    path = tmp_path / "plant.log"
    path.write_text("[WARN] [0.5] [dvsa.plant]: from before we followed\n")
    out = io.StringIO()
    fwd = LogForwarder(out=out, poll=10.0)
    fwd.follow("plant", path)
    with open(path, "a") as f:
        f.write(LOG + "[WARN] [4.0] [dvsa.plant]: half a li")  # the unfinished line waits
    fwd.flush()
    fwd.close()
    lines = out.getvalue().splitlines()
    assert lines == ["[plant] WARN: watchdog: newest command is 51.0 ms old (> command_timeout 50 ms): "
                     "applying zero torque", "[plant] ERROR: run 1 aborted"]
