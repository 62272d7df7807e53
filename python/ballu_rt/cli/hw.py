"""`ballu-rt hw scan|probe|read`: which chips answer on the robot's I²C bus, who they are, a few samples.

    ballu-rt hw scan                      # addresses that ACK on /dev/i2c-<hardware.i2c_bus> (smbus2)
    ballu-rt hw probe --robot ballu3      # each chip of the robot file: answers? the right ID?
    ballu-rt hw read --count 5            # a few samples through the C++ drivers (the poller's)
    ballu-rt hw probe --emulated          # the same against register-level emulated chips

Exit status: 0 when every expected chip answered with the right identity (probe, read), 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from ballu_rt.config.cli_options import add_quiet, add_robot, add_set
from ballu_rt.config.cli_types import positive_float, positive_int
from ballu_rt.robot import DEFAULT_ROBOT

#: What the emulated chips sense when nothing feeds them (`--emulated`): the robot standing still, level.
RESTING = {"specific_force_m_per_s2": (0.0, 0.0, 9.80665), "angular_rate_rad_per_s": (0.0, 0.0, 0.0),
           "temp_c": 25.0, "tof_range_m": 0.62, "joint_angle_rad": 0.0}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hw", help="the robot's I²C chips: scan, probe, read")
    hw_sub = p.add_subparsers(dest="hw_command", metavar="ACTION", required=True)
    for name, func, text in (("scan", _scan, "addresses that answer on the bus"),
                             ("probe", _probe, "each chip of the robot file: does it answer, is it who it "
                                               "should be"),
                             ("read", _read, "a few samples from every sensor through the C++ drivers")):
        q = hw_sub.add_parser(name, help=text, description=text)
        add_robot(q, DEFAULT_ROBOT, what=", for the bus and the chips' addresses")
        add_set(q)
        q.add_argument("--emulated", action="store_true",
                       help="the emulated bus with the robot's chips (no hardware needed)")
        q.add_argument("--device", help="the I²C device (default /dev/i2c-<hardware.i2c_bus>)")
        if name == "read":
            q.add_argument("--count", type=positive_int, default=5, help="samples per sensor (default 5)")
            q.add_argument("--timeout-s", type=positive_float, default=2.0,
                           help="give up on a sensor after this long (default 2)")
        add_quiet(q)
        q.set_defaults(func=func)


def _robot(args: argparse.Namespace) -> Any:
    from ballu_rt.robot import load_robot

    return load_robot(args.robot, dict(args.set))


def _access(args: argparse.Namespace, robot: Any) -> Any:
    from ballu_rt import hw
    from ballu_rt.hw.probe import CoreAccess, SmbusAccess

    if args.emulated:
        bus = hw.open_i2c(robot, emulated=True, sleep=False)
        _rest(bus, robot)
        return CoreAccess(bus)
    return SmbusAccess(args.device or f"/dev/i2c-{robot.hardware.i2c_bus}")


def _rest(bus: Any, robot: Any) -> None:
    h = robot.hardware
    bus.feed_imu(h.imu_address, RESTING["specific_force_m_per_s2"], RESTING["angular_rate_rad_per_s"],
                 RESTING["temp_c"])
    for a in h.tof_addresses:
        bus.feed_tof(a, RESTING["tof_range_m"], 11)
    for a in h.encoder_addresses:
        bus.feed_encoder(a, RESTING["joint_angle_rad"], False, False)


def _scan(args: argparse.Namespace) -> int:
    from ballu_rt import hw
    from ballu_rt.hw.probe import scan

    robot = _robot(args)
    access = _access(args, robot)
    expected = {a: f"{n} ({c})" for n, c, a in hw.chips(robot)}
    found = scan(access)
    print(f"{access.name}: {len(found)} device(s) answer")
    for a in found:
        print(f"  {a:#04x}  {expected.get(a, 'not in ' + robot.name + '.yaml')}")
    missing = sorted(set(expected) - set(found))
    for a in missing:
        print(f"  {a:#04x}  {expected[a]}: NO ANSWER")
    return 0


def _probe(args: argparse.Namespace) -> int:
    from ballu_rt.hw.probe import probe

    robot = _robot(args)
    access = _access(args, robot)
    results = probe(access, robot)
    print(f"{robot.name} on {access.name}:")
    for r in results:
        print("  " + r.line())
    good = sum(r.identified for r in results)
    print(f"{good} of {len(results)} chips ok")
    return 0 if good == len(results) else 1


def _read(args: argparse.Namespace) -> int:
    from ballu_rt import hw

    robot = _robot(args)
    hwm = hw.core()
    i2c = hw.open_i2c(robot, emulated=args.emulated, device=args.device)
    if args.emulated:
        _rest(i2c, robot)
    s, h = robot.sensors, robot.hardware
    drivers: list[tuple[str, Any]] = [
        ("imu", hwm.Ism330dhcx(i2c, address=h.imu_address, odr_hz=s.imu_sample_rate_hz,
                               accel_full_scale_g=s.imu_accel_full_scale_g,
                               gyro_full_scale_dps=s.imu_gyro_full_scale_dps))]
    drivers += [(n, hwm.Vl53l0x(i2c, address=a, timing_budget_us=round(h.tof_timing_budget_ms * 1000)))
                for n, a in zip(hw.TOF_NAMES, h.tof_addresses, strict=True)]
    drivers += [(n, hwm.Am4096(i2c, address=a))
                for n, a in zip(hw.ENCODER_NAMES, h.encoder_addresses, strict=True)]
    print(f"{robot.name} on {i2c.name()}:")
    failures = 0
    for name, drv in drivers:
        if not drv.init():
            print(f"  {name:<15} init failed: {drv.health()['last_error']}")
            failures += 1
            continue
        samples: list[dict[str, Any]] = []
        end = time.monotonic() + args.timeout_s
        while len(samples) < args.count and time.monotonic() < end:
            sample = drv.read()
            if sample is None:
                time.sleep(0.001)
                continue
            samples.append(sample)
        health = drv.health()
        if len(samples) < args.count:
            failures += 1
        for sample in samples:
            print(f"  {name:<15} {_describe(sample)}")
        print(f"  {name:<15} {len(samples)} samples, health {health['state']}, {health['errors']} errors, "
              f"{health['retries']} retries")
    return 0 if failures == 0 else 1


def _describe(sample: dict[str, Any]) -> str:
    if "accel_m_per_s2" in sample:
        a, g = sample["accel_m_per_s2"], sample["gyro_rad_per_s"]
        return (f"accel [{a[0]:+7.3f} {a[1]:+7.3f} {a[2]:+7.3f}] m/s²  gyro [{g[0]:+6.3f} {g[1]:+6.3f} "
                f"{g[2]:+6.3f}] rad/s  {sample['temp_c']:.1f} °C")
    if "range_m" in sample:
        r = sample["range_m"]
        return f"range {r:.3f} m (status {sample['range_status']})" if math.isfinite(r) else \
            f"no range (status {sample['range_status']})"
    return (f"angle {math.degrees(sample['angle_rad']):+8.2f}° ({sample['counts']} counts)"
            f"{'' if sample['valid'] else '  INVALID'}")
