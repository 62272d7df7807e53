"""ballu-syncd through a fault-injecting proxy (tests/netfault.py): delay and jitter, a stall (the link is
declared lost, then resumed without loss), connection resets, corrupted bytes (refused frames, then recovery),
a bandwidth cap (latest channels coalesced, streams complete) — and the servo watchdog reaching the safe state
when the link stalls with the workstation's commands driving, recovering when it comes back."""

from __future__ import annotations

import time

import numpy as np
import pytest

from netfault import NetFault
from waiting import wait_for

from .test_syncd import SEND_DOWN, SEND_UP, free_port, hosts, imu_records  # noqa: F401 - the fixture


def start_via(tmp_path, robot, ws, port, key, proxy_address, *extra):
    robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_UP, "--recv",
                SEND_DOWN, "--link-timeout-s", "0.5", *extra)
    wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
    host, pport = proxy_address
    ws.start(tmp_path, "--connect", f"{host}:{pport}", "--key", str(key), "--send", SEND_DOWN, "--recv",
             SEND_UP, "--link-timeout-s", "0.5", *extra)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 15, "the link up")


class Seqs:
    def __init__(self, reader) -> None:
        self.reader, self.seqs, self.lost = reader, [], 0

    def drain(self) -> int:
        b = self.reader.read_new()
        if b is not None:
            self.seqs.extend(b.seqs.tolist())
            self.lost += b.lost
        return len(self.seqs)


def test_delay_stall_reset_and_corruption_lose_nothing_the_ring_holds(tmp_path, hosts) -> None:  # noqa: F811
    robot, ws, port, key = hosts
    with NetFault(("127.0.0.1", port)) as proxy:
        proxy.set(delay_ms=5, jitter_ms=3)
        start_via(tmp_path, robot, ws, port, key, proxy.address)
        imu = robot.bus.writer("imu")
        got = Seqs(ws.bus.reader("imu", start="oldest"))
        n = 0

        def write(count: int) -> None:
            nonlocal n
            imu_records(imu, n + 1, count)
            n += count

        write(200)
        wait_for(lambda: got.drain() >= n, 15, "200 records through 5 ± 3 ms")
        # A stall: nothing moves; the link is declared lost; records written meanwhile arrive after it.
        proxy.set(stall=True)
        write(100)
        wait_for(lambda: not bool(ws.link()["connected"]), 10, "the stalled link declared lost")
        proxy.set(stall=False)
        proxy.reset_connections()
        wait_for(lambda: got.drain() >= n, 20, "the records written during the stall")
        # A reset mid-stream.
        write(150)
        proxy.reset_connections()
        write(150)
        wait_for(lambda: got.drain() >= n, 20, "the records around a reset")
        # Corrupted bytes: the frame is refused (integrity), the session ends and a new one resumes.
        def refusals() -> int:
            return sum("refused a frame" in line or "refused a message" in line
                       for h in (robot, ws) for line in h.output().splitlines())

        before = refusals()
        proxy.set(corrupt_rate=1e-3)
        write(300)
        wait_for(lambda: refusals() > before, 20, "a tampered frame refused")
        proxy.set(corrupt_rate=0.0)
        proxy.reset_connections()
        wait_for(lambda: got.drain() >= n, 30, "every record after the corruption")
        assert got.seqs == list(range(1, n + 1)), "a record lost or delivered twice"
        assert got.lost == 0
        assert robot.proc.poll() is None and ws.proc.poll() is None
        assert wait_for(lambda: ws.link()["reconnects"] >= 2, 5, "the reconnects counted")


def test_a_bandwidth_cap_coalesces_latest_and_keeps_streams_complete(tmp_path, hosts) -> None:  # noqa: F811
    robot, ws, port, key = hosts
    with NetFault(("127.0.0.1", port)) as proxy:
        start_via(tmp_path, ws=ws, robot=robot, port=port, key=key, proxy_address=proxy.address)
        proxy.set("c2s", bandwidth_bps=64_000)  # the workstation's direction: knee_cmd
        knee = ws.bus.writer("knee_cmd")
        k = knee.new_record()
        last = 0
        for i in range(1000):  # 1000 commands in ~1 s: far more than 64 kbit/s carries
            k["knee_target_rad"] = [i, i]
            last = knee.write(k)
            time.sleep(0.001)
        cmd = robot.bus.reader("knee_cmd")
        final = wait_for(lambda: (s := cmd.read()) is not None and s.seq == last and s, 20,
                         "the newest command")
        assert final.record["knee_target_rad"][0] == 999
        assert ws.link()["records_sent"] < 1000  # coalesced: only the newest of what piled up was sent
        imu = robot.bus.writer("imu")
        imu_records(imu, 1, 500)
        got = Seqs(ws.bus.reader("imu", start="oldest"))
        wait_for(lambda: got.drain() >= 500, 20, "the stream, complete")
        assert got.seqs == list(range(1, 501))


def test_the_servo_watchdog_goes_safe_when_the_link_stalls(tmp_path, hosts) -> None:  # noqa: F811
    from ballu_rt import hw
    from ballu_rt.robot import load_robot

    robot, ws, port, key = hosts
    hwm = hw.core()
    ballu = load_robot("ballu2")
    with NetFault(("127.0.0.1", port)) as proxy:
        proxy.set(delay_ms=5, jitter_ms=3)
        start_via(tmp_path, robot, ws, port, key, proxy.address)
        fs = hwm.FakePwmSysfs()
        outs = [hwm.SysfsPwm(fs, "/sys/class/pwm", 0, ch) for ch in (0, 1)]
        driver = hwm.ServoDriver(outs, hw.servo_config(ballu))
        driver.open()
        driver.start()
        knee, servo = hw.knee_servo_table(ballu)
        bridge = hwm.ServoBridge(driver, robot.bus._core, {"knee_table_rad": knee, "servo_table_rad": servo})
        bridge.start()
        try:
            w = ws.bus.writer("knee_cmd")
            rec = w.new_record()
            rec["knee_target_rad"] = [np.interp(1.2, servo, knee)] * 2
            rec["enable"] = True

            def drive(seconds: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    w.write(rec)
                    time.sleep(0.01)

            wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 20, "the link up")
            end = time.monotonic() + 20  # the first commands through the proxy (a loaded machine: seconds)
            while time.monotonic() < end and driver.status()["watchdog_tripped"]:
                drive(0.1)
            drive(1.0)
            assert not driver.status()["watchdog_tripped"]  # fresh commands over the link: no trip
            proxy.set(stall=True)
            t0 = time.monotonic()
            drive(0.05)
            wait_for(lambda: driver.status()["watchdog_tripped"], 5, "the watchdog")
            tripped_after = time.monotonic() - t0
            assert tripped_after < 1.0  # the timeout (100 ms) after the last command that got through
            time.sleep(0.3)
            safe = hw.servo_calibrations(ballu)[0].pulse_us(ballu.servos.relaxed_command_rad)
            assert driver.status()["pulse_us"][0] == pytest.approx(safe, abs=1.0)
            proxy.set(stall=False)
            proxy.reset_connections()
            end = time.monotonic() + 20
            while time.monotonic() < end and driver.status()["watchdog_tripped"]:
                drive(0.1)
            assert not driver.status()["watchdog_tripped"]  # the link back: commands drive again
        finally:
            bridge.stop()
            driver.stop()
