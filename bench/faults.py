"""Every fault of dvsa_bringup.faults on a fresh graph: one table (fault, expected, observed, lost).

    .venv/bin/python bench/faults.py [--only NAME ...] [--json bench/results/faults.json]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from _common import write_json  # noqa: E402
from dvsa_harness import faults  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--only", nargs="*", choices=sorted(faults.ALL), default=None)
    p.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "faults.json")
    a = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="dvsa-faults-") as tmp:
        for name in a.only or faults.ALL:
            print(f"fault: {name} ...", flush=True)
            run_dir = Path(tmp) / name
            run_dir.mkdir()
            try:
                r = faults.ALL[name](run_dir)
            except Exception as exc:  # noqa: BLE001 - one broken fault must not hide the others
                r = faults.result(name, "(runs)", f"raised {type(exc).__name__}: {exc}", -1, False)
            r.pop("summary", None)
            rows.append({"name": name, **r})
    table = Table(title="faults")
    for col in ("fault", "expected", "observed", "lost", "ok"):
        table.add_column(col, overflow="fold")
    for r in rows:
        table.add_row(r["fault"], r["expected"], r["observed"], str(r["lost"]), "yes" if r["ok"] else "NO")
    Console(width=200).print(table)
    write_json(a.json, rows)
    print(f"wrote {a.json}")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
