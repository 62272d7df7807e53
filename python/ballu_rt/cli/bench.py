"""`ballu-rt bench`: run the performance measurements of benchmarks/ (results as JSON)."""

from __future__ import annotations

import argparse
import subprocess
import sys

from ballu_rt.config.cli_options import add_out, add_quiet
from ballu_rt.errors import BalluError


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser("bench", help="run a benchmark (results as JSON)", description=__doc__)
    sub = bench.add_subparsers(dest="bench_command", metavar="BENCHMARK", required=True)
    p = sub.add_parser("bus", help="bus latency and throughput vs iceoryx2, eCAL, ZeroMQ, shared_memory",
                       description="One-way latency (p50/p99/p99.9, 64 B and 4 KiB, polling and blocking) "
                                   "and throughput between two processes, for ballu-rt C++ and Python and "
                                   "its peers.")
    add_out(p, "the results to FILE (JSON), e.g. benchmarks/results/bus.json (required)", kind="FILE",
            old=("--json",))
    p.add_argument("--quick", action="store_true", help="fewer samples: a smoke run (about 30 s)")
    p.add_argument("--peers", default=None, help="comma-separated subset of peers (substring of their names)")
    add_quiet(p)
    p.set_defaults(func=_bus)
    s = sub.add_parser("sync", help="sync link latency, throughput, CPU vs raw TCP, ZeroMQ, Zenoh",
                       description="One-way latency (64 B, 4 KiB) through two ballu-syncd over loopback and "
                                   "through the fault proxy at 5 ± 3 ms, stream throughput, CPU per 1k "
                                   "records/s; raw TCP, ZeroMQ and Zenoh side by side in the same run.")
    add_out(s, "the results to FILE (JSON), e.g. benchmarks/results/sync.json (required)", kind="FILE",
            old=("--json",))
    s.add_argument("--quick", action="store_true", help="fewer samples: a smoke run (about 30 s)")
    add_quiet(s)
    s.set_defaults(func=_sync)
    c = sub.add_parser("camera", help="camera tracker: time per frame, walking on its state vs on truth",
                       description="The camera LED tracker of §4.5.2: time per frame of rendering, "
                                   "detection, deprojection and filtering, the tracked state's error, and "
                                   "the data-driven controller walking on the camera state vs on the "
                                   "simulator's truth (same seeds; about 10 minutes, --quick about 2).")
    add_out(c, "the results to FILE (JSON), e.g. benchmarks/results/camera.json (required)", kind="FILE",
            old=("--json",))
    c.add_argument("--quick", action="store_true", help="one seed, 20 s walks: a smoke run (about 2 min)")
    add_quiet(c)
    c.set_defaults(func=_camera)
    e = sub.add_parser("estimation", help="the on-board estimator: cost, errors vs truth, walking on it",
                       description="Update cost per IMU sample and per control period (with the Pi Zero 2 W "
                                   "estimate of benchmarks/hw), RMS errors against the simulator's truth, "
                                   "and walking on the estimate vs on the truth, same seeds.")
    add_out(e, "the results to FILE (JSON), e.g. benchmarks/results/estimation.json (required)", kind="FILE",
            old=("--json",))
    e.add_argument("--quick", action="store_true", help="one seed, 20 s walks (about 30 s)")
    add_quiet(e)
    e.set_defaults(func=_estimation)


def _run_script(name: str, args: argparse.Namespace, extra: list[str]) -> int:
    """Run benchmarks/<name>/run.py of the checkout with --out and the shared options."""
    from ballu_rt.config.paths import checkout_dir

    if args.out is None:
        raise BalluError(f"ballu-rt bench {name} needs --out FILE, e.g. --out benchmarks/results/{name}.json")
    script = checkout_dir("benchmarks", "`ballu-rt bench`") / name / "run.py"
    if not script.is_file():
        raise BalluError(f"{script} not found: the benchmarks need a source checkout of ballu-rt")
    cmd = [sys.executable, str(script), "--out", str(args.out)]
    if args.quick:
        cmd.append("--quick")
    if args.quiet:
        cmd.append("--quiet")
    return subprocess.call(cmd + extra)


def _camera(args: argparse.Namespace) -> int:
    return _run_script("camera", args, [])


def _estimation(args: argparse.Namespace) -> int:
    return _run_script("estimation", args, [])


def _sync(args: argparse.Namespace) -> int:
    return _run_script("sync", args, [])


def _bus(args: argparse.Namespace) -> int:
    return _run_script("bus", args, ["--peers", args.peers] if args.peers else [])
