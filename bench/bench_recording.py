"""Recording: bag size, recorder CPU and losses of each chunk compression of the recorder, at 1 kHz.

For each choice of the recorder's ``compression`` (``none``, ``zstd_fast``, ``zstd_small``: rosbag2's
MCAP storage presets, ``dvsa_bringup.bag.writer.COMPRESSIONS``) the 4-process realtime graph runs
for ``--seconds`` (plant, clutch_manager, lqr_controller, recorder; a stiffness switch every second,
as the soak) and this prints, per choice:

- bag MB per minute and the chunks' compression ratio;
- messages recorded per second (fewer when a loaded host keeps the controller from answering every
  state: compare CPU per message);
- the recorder's CPU %, and how much of it compressing the chunks takes (timed again afterwards on
  the bag's own chunks, so apart from the host's load);
- joint states lost plant -> recorder (target 0) and dropped by the recorder;
- the writer's worst backlog (max queue depth, and that many messages in ms at the recorded rate)
  and its chunk close time (mean / max [ms]: compressing and writing one chunk, what a flush adds
  to the write latency);
- the plant's and the controller's CPU and the states answered (compression must not starve the loop).

The real graph, not a synthetic 1 kHz publisher: a compressed size depends on what the messages
hold (states that change every step, diagnostics text), and the question is whether the recorder
keeps every message at 1 kHz while it shares this host's 2 cores with the plant and the
controller: a publisher of our own would leave it a core to itself. The recorder's own figures
(queue depth, chunk close time, drops) come from its bag's custom data, so they are its alone.

    .venv/bin/python bench/bench_recording.py [--seconds 60] [--choices none zstd_fast zstd_small]
        [--flush-period 0.5] [--json bench/results/bench_recording.json]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

from _common import write_json  # noqa: E402
from dvsa_harness.longrun import run_realtime_graph  # noqa: E402

from dvsa_bringup.bag.readers import RosbagReader  # noqa: E402
from dvsa_bringup.bag.writer import COMPRESSIONS  # noqa: E402


def chunk_stats(bag: Path, compression: str, recorded_s: float) -> dict[str, float]:
    """The bag's MCAP chunks: count, mean uncompressed size [KiB], compression ratio, and the CPU that
    compressing them takes, timed again here [% of one core over the recording]: the compression's
    own cost, apart from whatever else loads the host during the run."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    level = COMPRESSIONS[compression].level
    chunks, raw, packed, cpu = 0, 0, 0, 0.0
    with next(bag.glob("*.mcap")).open("rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if not isinstance(record, Chunk):
                continue
            chunks, raw, packed = chunks + 1, raw + record.uncompressed_size, packed + len(record.data)
            if level is not None:
                data = zstandard.decompress(record.data, record.uncompressed_size)
                start = time.thread_time()
                zstandard.ZstdCompressor(level=level).compress(data)
                cpu += time.thread_time() - start
    return {"chunks": chunks, "chunk_kib_mean": raw / max(chunks, 1) / 1024, "ratio": raw / max(packed, 1),
            "compress_cpu_percent": 100 * cpu / recorded_s}


def record(run_dir: Path, compression: str, seconds: float, flush_period: float) -> dict[str, Any]:
    """One choice: the realtime graph for ``seconds``, recorded with ``compression``; its figures."""
    run_dir.mkdir(parents=True)
    params = run_dir / "recorder.yaml"  # after config/dvsa.yaml: the recorder's choice (the others ignore it)
    params.write_text(f"/**:\n  ros__parameters:\n    compression: {compression}\n    flush_period: {flush_period}\n")
    r = run_realtime_graph(run_dir, seconds, switch_period=1.0, params_files=[params], say=print)
    bag = Path(r.pop("bag"))
    custom = RosbagReader(bag).custom_data()
    recorded_s = r["joint_states"]["recorded"] / 1000.0
    messages_per_s = float(custom.get("dvsa.recorder.received", "nan")) / max(recorded_s, 1e-9)
    depth = int(custom.get("dvsa.recorder.max_queue_depth", -1))
    return {
        "compression": compression, "flush_period_s": flush_period,
        "bag_mb": r["bag_mb"], "mb_per_min": r["bag_mb"] / recorded_s * 60, **chunk_stats(bag, compression, recorded_s),
        "messages_per_s": messages_per_s,
        "recorder_cpu_percent": r["processes"]["recorder"]["cpu_percent"],
        "plant_cpu_percent": r["processes"]["plant"]["cpu_percent"],
        "controller_cpu_percent": r["processes"]["lqr_controller"]["cpu_percent"],
        "lost_plant_to_recorder": r["joint_states"]["lost_plant_to_recorder"],
        "dropped_by_recorder": int(custom.get("dvsa.recorder.dropped", -1)),
        "answered_fraction": r["controller"]["answered_fraction"],
        "late_steps": r["late_steps"], "skipped_steps": r["skipped_steps"],
        "max_queue_depth": depth, "max_backlog_ms": 1e3 * depth / messages_per_s,
        "flush_ms_mean": float(custom.get("dvsa.recorder.flush_ms_mean", "nan")),
        "flush_ms_max": float(custom.get("dvsa.recorder.flush_ms_max", "nan")),
        "graph": r,
    }


COLUMNS = (  # (heading, format of one choice's figures)
    ("compression", "{compression}"),
    ("MB/min", "{mb_per_min:.2f}"),
    ("ratio", "{ratio:.2f}"),
    ("msg/s", "{messages_per_s:.0f}"),
    ("recorder CPU %", "{recorder_cpu_percent:.1f}"),
    ("of it zstd", "{compress_cpu_percent:.2f}"),
    ("lost (target 0)", "{lost_plant_to_recorder}"),
    ("dropped", "{dropped_by_recorder}"),
    ("max queue (ms)", "{max_queue_depth} ({max_backlog_ms:.0f})"),
    ("chunk close ms mean/max", "{flush_ms_mean:.1f} / {flush_ms_max:.1f}"),
    ("plant, ctrl CPU %", "{plant_cpu_percent:.0f}, {controller_cpu_percent:.0f}"),
    ("answered %", "{answered_pct:.2f}"),
)


def print_table(results: list[dict[str, Any]]) -> None:
    cells = [[head for head, _ in COLUMNS]]
    cells += [[fmt.format(answered_pct=100 * r["answered_fraction"], **r) for _, fmt in COLUMNS] for r in results]
    widths = [max(len(row[i]) for row in cells) for i in range(len(COLUMNS))]
    for row in cells:
        print("  ".join(cell.rjust(w) for cell, w in zip(row, widths)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0, help="measured seconds per choice")
    p.add_argument("--choices", nargs="+", default=list(COMPRESSIONS), choices=list(COMPRESSIONS))
    p.add_argument("--flush-period", type=float, default=0.5,
                   help="the recorder's flush_period [s] (config/dvsa.yaml's); longer lets chunks fill")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="dvsa-bench-recording-") as tmp:
        for compression in a.choices:
            print(f"\n--- compression {compression}: {a.seconds:g} s of the realtime graph ---", flush=True)
            results.append(record(Path(tmp) / compression, compression, a.seconds, a.flush_period))
    print(f"\nrealtime graph, {a.seconds:g} s per choice, flush_period {a.flush_period:g} s, a switch every second:")
    print_table(results)
    write_json(a.json, {"seconds": a.seconds, "flush_period_s": a.flush_period,
                        "choices": {r["compression"]: r for r in results}})


if __name__ == "__main__":
    main()
