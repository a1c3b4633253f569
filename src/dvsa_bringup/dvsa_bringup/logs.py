"""Forwarding the nodes' warnings to the orchestrator's console while a graph runs.

Every node logs to ``<run>/logs/<node>.log``; a user watching ``dvsa up`` must still see a
refused reference or a tripping watchdog as it happens. WARN and above are printed prefixed with
the node's name; one message repeating is printed at most once per ``period`` seconds, with the
number of repeats held back (rclpy's own throttling works per call site, not across a flood).
"""
from __future__ import annotations

import re
import sys
import threading
import time
from pathlib import Path
from typing import Callable, TextIO

# [WARN] [1797346146.321955537] [dvsa.plant]: message
LINE = re.compile(r"^\[(WARN|ERROR|FATAL)\] \[[0-9.]+\] \[[^\]]*\]: (.*)$")
DIGITS = re.compile(r"[-+]?\d+(\.\d+)?")


class Throttle:
    """At most one line per (node, message shape) every ``period`` [s]; counts what it held back."""

    def __init__(self, period: float = 2.0) -> None:
        self.period = period
        self._last: dict[tuple[str, str], float] = {}
        self._held: dict[tuple[str, str], int] = {}

    def admit(self, node: str, level: str, message: str, now: float) -> str | None:
        key = (node, DIGITS.sub("#", message))  # "51.0 ms old" and "52.0 ms old" are one message
        if now - self._last.get(key, float("-inf")) < self.period:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now
        held = self._held.pop(key, 0)
        return f"[{node}] {level}: {message}" + (f"  (+{held} like it)" if held else "")


def warnings_in(text: str) -> list[tuple[str, str]]:
    """The (level, message) of every WARN/ERROR/FATAL line of a node's log text."""
    return [(m.group(1), m.group(2)) for m in map(LINE.match, text.splitlines()) if m]


class LogForwarder:
    """A thread following log files and printing their warnings to ``out`` (default stderr)."""

    def __init__(self, out: TextIO | None = None, period: float = 2.0, poll: float = 0.2,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.out = out or sys.stderr
        self.throttle = Throttle(period)
        self.poll = poll
        self.clock = clock
        self._files: dict[str, tuple[Path, int]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def follow(self, node: str, path: Path) -> None:
        with self._lock:
            self._files[node] = (path, path.stat().st_size if path.exists() else 0)
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="log-forwarder", daemon=True)
            self._thread.start()

    def flush(self) -> None:
        """Read and print what the files hold now."""
        with self._lock:
            files = dict(self._files)
        for node, (path, offset) in files.items():
            try:
                with open(path, "rb") as f:
                    f.seek(offset)
                    chunk = f.read()
            except OSError:
                continue
            complete = chunk[: chunk.rfind(b"\n") + 1]  # a line still being written waits
            with self._lock:
                self._files[node] = (path, offset + len(complete))
            for level, message in warnings_in(complete.decode(errors="replace")):
                line = self.throttle.admit(node, level, message, self.clock())
                if line:
                    print(line, file=self.out, flush=True)

    def _run(self) -> None:
        while not self._stop.wait(self.poll):
            self.flush()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.flush()
