"""``dvsa study STUDY.yaml``: many closed-loop runs on Dask, one Parquet table, summary, figures, report."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from ..errors import RunFolderError
from ..runs import new_run_dir
from .spec import StudyError

HELP = "robustness and sensitivity study of config/studies/*.yaml on Dask (Parquet, summary, figures, report)"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``study`` on the ``dvsa`` subparsers (``--runs`` comes from the top-level parser)."""
    p = subparsers.add_parser("study", help=HELP, description=HELP)
    _options(p)
    return p


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("study_file", type=Path, help="the study (e.g. config/studies/mismatch-sobol.yaml)")
    p.add_argument("--workers", type=int, default=2, help="local cluster workers (default 2; 0: no Dask, this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="an existing Dask scheduler (tcp://host:8786, tls://host:8786) instead of a local cluster")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for --scheduler (default 10)")
    p.add_argument("--tls-ca-file", default=None, help="CA certificate for a tls:// scheduler")
    p.add_argument("--tls-cert", default=None, help="this client's certificate for a tls:// scheduler")
    p.add_argument("--tls-key", default=None, help="this client's private key for a tls:// scheduler")
    p.add_argument("--resume", nargs="?", const="latest", default=None, metavar="RUN_DIR",
                   help="finish a killed study: its run folder, or the newest one of this study")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verify", type=int, default=0, metavar="K",
                   help="then replay K of the runs through the ROS graph in lockstep and report the largest "
                        "difference of its joint_states from the study's result (target 1e-6 rad)")


def main(argv: Sequence[str] | None = None) -> int:
    """``dvsa study`` as a program of its own (``python -m dvsa_bringup.study``)."""
    p = argparse.ArgumentParser(prog="dvsa study", description=HELP)
    p.add_argument("--runs", type=Path, default=Path("runs"), help="folder for run outputs (default: ./runs)")
    _options(p)
    return run(p.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except StudyError as exc:
        print(f"dvsa study: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dvsa study: interrupted; finished chunks are kept, run again with --resume", file=sys.stderr)
        return 130


def _security(args: argparse.Namespace):
    given = [args.tls_ca_file, args.tls_cert, args.tls_key]
    if not any(given):
        return None  # distributed's own config (DASK_DISTRIBUTED__COMM__TLS__...) still applies
    if not all(given):
        raise StudyError("--tls-ca-file, --tls-cert and --tls-key go together (all three for a tls:// scheduler)")
    for f in given:
        if not Path(f).is_file():
            raise StudyError(f"TLS file {f} does not exist")
    from distributed.security import Security

    return Security(tls_ca_file=args.tls_ca_file, tls_client_cert=args.tls_cert, tls_client_key=args.tls_key,
                    require_encryption=True)


def _run_dir(args: argparse.Namespace, study) -> Path:
    if args.resume is None:
        try:
            return new_run_dir(args.runs, f"study_{study.name}")
        except RunFolderError as exc:
            raise StudyError(str(exc)) from None
    if args.resume != "latest":
        path = Path(args.resume)
        if not (path / "chunks").is_dir():
            raise StudyError(f"--resume {path}: not a study run folder (no chunks/ inside)")
        return path
    found = sorted(p for p in Path(args.runs).glob(f"*_study_{study.name}*") if (p / "chunks").is_dir())
    if not found:
        raise StudyError(f"--resume: no run folder of study {study.name!r} under {args.runs}")
    return found[-1]


def _run(args: argparse.Namespace) -> int:
    from . import execute, report, sampling, spec, summary, verify

    study = spec.load(args.study_file)
    if args.workers < 0:
        raise StudyError(f"--workers must be >= 0 (0: run in this process), got {args.workers}")
    if args.scheduler and "://" not in args.scheduler:
        raise StudyError(f"--scheduler {args.scheduler!r}: give protocol://host:port, e.g. tcp://127.0.0.1:8786")
    verify.check(study, args.verify)
    security = _security(args)
    client = None
    if args.scheduler or args.workers > 0:  # connect before any work: a bad scheduler stops here
        client = execute.connect(args.scheduler, args.workers, security, args.connect_timeout)
    try:
        run_dir = _run_dir(args, study)
        store = execute.ChunkStore(run_dir / "chunks", study)
        (run_dir / "study.yaml").write_text(Path(args.study_file).read_text())
        total = sampling.count(study) * len(study.controllers)
        done = execute.chunk_runs(c for c in execute.chunks(study) if store.done(c))
        where = args.scheduler or (f"local cluster, {args.workers} workers" if client else "this process")
        print(f"study {study.name}: {len(study.controllers)} controllers x {sampling.count(study)} runs "
              f"({study.design}) on {where} -> {run_dir}" + (f"; resuming, {done} runs done" if done else ""))
        start = time.monotonic()
        bar, advance = execute.progress_bar(total, done, enabled=not args.no_progress)
        with bar:
            computed = execute.execute(study, store, client, advance)
        wall = time.monotonic() - start
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()
    df = store.table()
    df.to_parquet(run_dir / "runs.parquet", index=False)
    result = summary.summarize(study, df)
    result["wall_s"], result["runs_computed"] = wall, computed
    if args.verify:
        result["verify"] = checked = verify.run(study, df, args.verify, run_dir)
        print(f"verify: {checked['replayed']} runs on the ROS graph, largest angle difference "
              f"{checked['max_angle_diff_rad']:.3g} rad (target <= {verify.TARGET:g}): "
              f"{'ok' if checked['ok'] else 'FAILED'}" + (f"; {checked['note']}" if "note" in checked else ""))
    summary.write_summary(run_dir / "summary.json", result)
    figs = summary.figures(study, df, result, run_dir)
    rep = report.write(study, result, figs, run_dir)
    rate = computed / wall if wall > 0 else float("nan")
    print(f"{computed} runs in {wall:.1f} s ({rate:,.0f} runs/s); table: {run_dir / 'runs.parquet'}; report: {rep}")
    for name, entry in result["controllers"].items():
        print(f"  {name}: success {100 * entry['success_rate']:.1f} %, stable {100 * entry['stable_rate']:.1f} %")
    return 0 if not args.verify or result["verify"]["ok"] else 1
