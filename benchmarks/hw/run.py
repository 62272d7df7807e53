"""The on-board stack in hardware-in-the-loop (config/hil.yaml), measured, written as JSON.

    .venv/bin/python benchmarks/hw/run.py [--duration 40] [--out benchmarks/results/hw.json] [-q]

- poller period jitter per sensor: the intervals between consecutive samples' times (t_ns, taken by the C++
  poller at the read) of imu, each ToF and joint_enc, from the run's log; p50/p99/max of the interval and of
  |interval − nominal period|;
- sample → command latency: for every servo_cmd that answers a new knee_cmd, the time from the newest IMU
  (and encoder) sample published before the controller published that knee_cmd to the moment the servo driver
  wrote the pulse (servo_cmd.t_ns). The command is computed from `state`, which the on-board estimator
  writes from the samples (issue 14), so this is the age of the newest sample at the decision (the estimator
  and the controller in between) plus the command path (knee_cmd → PWM); both parts are reported;
- CPU (user + system time over the window) and peak RSS of the on-board processes (sensor poller, servo
  driver, estimator, controller), and an estimate of the Raspberry Pi Zero 2 W's load: CPU time × the ratio
  of this machine's 7-Zip single-thread rating (`7z b -mmt1`, measured here when 7z is installed) to the
  Zero 2 W's (835 MIPS at 1 GHz, one core: Thomas Kaiser, "A quick look at RPi Zero 2 W",
  github.com/ThomasKaiser/Knowledge/articles/Quick_Review_of_RPi_Zero_2_W.md). 7-Zip is integer and memory
  work, as a Python node's interpreter loop is; the estimate is an order of magnitude, not a measurement on
  the Pi.

Goals (issue 12): the on-board stack under 25 % of one Pi core; sample → command p99 under one control period
(10 ms). The machine is shared and not real-time tuned: read the numbers as this machine's.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[2]
ONBOARD = ("sensor_poller", "servo_driver", "estimator", "controller")
ZERO2W_7ZIP_MIPS_1CORE = 835.0  # Thomas Kaiser's review (module docstring), 1000 MHz, one core
CLK_TCK = os.sysconf("SC_CLK_TCK")


def wait_for(pred: Any, timeout_s: float = 120.0, poll_s: float = 0.01) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(poll_s)
    raise TimeoutError


def pct(values: Any, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


def summary_ms(values_ns: Any) -> dict[str, float]:
    v = np.asarray(values_ns, dtype=float) * 1e-6
    return {"n": len(v), "p50_ms": pct(v, 50), "p99_ms": pct(v, 99), "max_ms": float(v.max()) if len(v) else
            float("nan")}


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15 of stat)


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds per thread name (the C++ threads are named: ballu-poller, ballu-servo, ...)."""
    out: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / CLK_TCK
    return out


def rss_mb(pid: int, key: str = "VmHWM") -> float:
    m = re.search(rf"^{key}:\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text(), re.M)
    return int(m.group(1)) / 1024 if m else float("nan")


def seven_zip_mips() -> float | None:
    exe = shutil.which("7z") or shutil.which("7za")
    if exe is None:
        return None
    out = subprocess.run([exe, "b", "-mmt1"], capture_output=True, text=True, timeout=600).stdout
    m = re.search(r"^Tot:\s+\d+\s+\d+\s+(\d+)", out, re.M)
    return float(m.group(1)) if m else None


class Latency:
    """Watches servo_cmd; for each new knee_cmd it answers: sample age at the decision and command → PWM."""

    def __init__(self, bus: Any) -> None:
        self.servo = bus.reader("servo_cmd")
        self.knee = bus.reader("knee_cmd")
        self.streams = {name: bus.reader(name) for name in ("imu", "joint_enc")}
        self.recent = {name: deque(maxlen=256) for name in self.streams}  # (publish ns, sample t_ns)
        self.last_seq = 0
        self.age: dict[str, list[int]] = {name: [] for name in self.streams}
        self.total: dict[str, list[int]] = {name: [] for name in self.streams}
        self.command_path: list[int] = []

    def _drain(self, name: str) -> None:
        batch = self.streams[name].read_new()
        if batch is not None:
            pairs = zip(batch.t_ns.tolist(), batch.records["t_ns"].tolist(), strict=True)
            self.recent[name].extend(pairs)

    def poll(self, timeout_s: float) -> None:
        for name in self.streams:
            self._drain(name)
        s = self.servo.wait(timeout_s=timeout_s)
        if s is None:
            return
        seq = int(s.record["knee_cmd_seq"])
        if seq == self.last_seq or seq == 0 or bool(s.record["watchdog_tripped"]):
            return
        self.last_seq = seq
        k = self.knee.read()
        if k is None or k.seq != seq:
            return  # a newer command already: this one's publish time is gone
        written = int(s.record["t_ns"])
        self.command_path.append(written - k.t_ns)
        for name in self.streams:
            self._drain(name)
            before = [t for pub, t in self.recent[name] if pub <= k.t_ns]
            if before:
                self.age[name].append(k.t_ns - before[-1])
                self.total[name].append(written - before[-1])


def stream_jitter(log: Any) -> dict[str, Any]:
    out = {}
    nominal = {"imu": 1 / 104.0, "joint_enc": 1 / 200.0, "tof_left": 0.033, "tof_right": 0.033}
    for name in ("imu", "joint_enc", "tof_left", "tof_right"):
        if name.startswith("tof"):
            rec = log["tof"].records
            t = rec["t_ns"][rec["sensor"] == (0 if name == "tof_left" else 1)]
        else:
            t = log[name].records["t_ns"]
        d = np.diff(t.astype(np.int64))
        period_ns = nominal[name] * 1e9
        out[name] = {"samples": len(t), "nominal_period_ms": period_ns * 1e-6,
                     "rate_hz": (len(t) - 1) / ((t[-1] - t[0]) * 1e-9),
                     "period": summary_ms(d), "jitter": summary_ms(np.abs(d - period_ns))}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=40.0, help="HIL run, wall seconds (default 40)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "hw.json")
    p.add_argument("-q", "--quiet", action="store_true")
    a = p.parse_args()
    from ballu_rt.bus import Bus
    from ballu_rt.log import read_log
    from ballu_rt.supervisor.control_socket import ControlClient, SupervisorNotRunning

    tmp = Path(tempfile.mkdtemp(prefix="ballu-bench-hw-"))
    runtime, run_dir, ns = tmp / "run", tmp / "hil", f"benchhw{os.getpid()}"
    env = {**os.environ, "BALLU_RUNTIME_DIR": str(runtime)}
    argv = [sys.executable, "-m", "ballu_rt.cli", "up", str(REPO / "config/hil.yaml"), "-n", ns, "--out",
            str(run_dir), "--no-progress", "--no-after-stop", "-q", "--duration", str(a.duration)]
    out = open(tmp / "supervisor.out", "wb")  # noqa: SIM115
    sup = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT)

    def status() -> dict[str, Any] | None:
        try:
            with ControlClient(runtime / f"{ns}.sock", timeout_s=2.0) as c:
                return c.request("status")
        except (SupervisorNotRunning, OSError):
            return None

    try:
        st = wait_for(lambda: (s := status()) and all(p["state"] == "running" for p in s["processes"]) and s)
        pids = {p["name"]: p["pid"] for p in st["processes"] if p["name"] in ONBOARD}
        time.sleep(3.0)  # past start-up
        bus = Bus.attach(ns)
        lat = Latency(bus)
        window = max(5.0, a.duration - 10.0)
        cpu0 = {n: cpu_s(pid) for n, pid in pids.items()}
        threads0 = {n: thread_cpu_s(pid) for n, pid in pids.items()}
        t0 = time.monotonic()
        bar = tqdm(total=round(window), desc="hil", unit="s", disable=a.quiet, leave=False)
        while (elapsed := time.monotonic() - t0) < window:
            lat.poll(0.05)
            if round(elapsed) > bar.n:
                bar.update(round(elapsed) - bar.n)
        bar.close()
        wall = time.monotonic() - t0
        cpu = {n: (cpu_s(pid) - cpu0[n]) / wall for n, pid in pids.items()}
        threads = {n: {t: (v - threads0[n].get(t, 0.0)) / wall for t, v in thread_cpu_s(pid).items()}
                   for n, pid in pids.items()}
        rss = {n: rss_mb(pid) for n, pid in pids.items()}
        code = sup.wait(timeout=a.duration + 120)
    finally:
        if sup.poll() is None:
            sup.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                sup.wait(timeout=60)
        out.close()
    log = read_log(run_dir / "log")
    here_mips = seven_zip_mips()
    factor = here_mips / ZERO2W_7ZIP_MIPS_1CORE if here_mips else None
    total = sum(cpu.values())
    result = {
        "machine": {"platform": platform.platform(), "cpu": platform.processor() or platform.machine(),
                    "cores": os.cpu_count(), "python": platform.python_version()},
        "run": {"config": "config/hil.yaml", "duration_s": a.duration, "window_s": round(wall, 1),
                "supervisor_exit": code},
        "poller": stream_jitter(log),
        "latency": {
            "sample_to_command_imu": summary_ms(lat.total["imu"]),
            "sample_to_command_joint_enc": summary_ms(lat.total["joint_enc"]),
            "sample_age_at_decision_imu": summary_ms(lat.age["imu"]),
            "knee_cmd_to_pwm": summary_ms(lat.command_path),
            "goal_p99_ms": 10.0,
        },
        "cpu_fraction_of_one_core": {**cpu, "total": total},
        "cpu_fraction_by_thread": threads,
        "peak_rss_mb": rss,
        "pi_zero_2w_estimate": {
            "assumption": "CPU time scales with single-thread 7-Zip MIPS: this machine (7z b -mmt1) vs the "
                          "Zero 2 W's 835 MIPS at 1 GHz (Thomas Kaiser's review; see the module docstring)",
            "this_machine_7zip_mips_1core": here_mips,
            "zero2w_7zip_mips_1core": ZERO2W_7ZIP_MIPS_1CORE,
            "slowdown": factor,
            "cpu_fraction_of_one_core": {n: v * factor for n, v in cpu.items()} if factor else None,
            "total": total * factor if factor else None,
            "goal": 0.25,
            "memory_mb_of_512": sum(rss.values()),
        },
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2) + "\n")
    shutil.rmtree(tmp, ignore_errors=True)
    j = result["poller"]
    print(f"poller jitter p99: imu {j['imu']['jitter']['p99_ms']:.2f} ms, joint_enc "
          f"{j['joint_enc']['jitter']['p99_ms']:.2f} ms, tof {j['tof_left']['jitter']['p99_ms']:.2f} ms; "
          f"sample→command p99 {result['latency']['sample_to_command_imu']['p99_ms']:.2f} ms "
          f"(knee_cmd→PWM p99 {result['latency']['knee_cmd_to_pwm']['p99_ms']:.3f} ms)")
    est = result["pi_zero_2w_estimate"]["total"]
    print(f"on-board CPU here {total * 100:.1f} % of a core" +
          (f", Pi Zero 2 W ≈ {est * 100:.0f} % (×{factor:.1f})" if est else "") +
          f", RSS {sum(rss.values()):.0f} MB; results: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
