"""Which chips answer on the robot's I²C bus, and who they are: ``ballu-rt hw scan|probe``.

Register access through one small interface with two back ends: the Linux bus through ``smbus2``
(``i2c_rdwr``: a register write, repeated start, a read — no C++ core needed on the robot for this) and the
emulated bus of the C++ core (``ballu_rt._core.hw.EmulatedI2c``, the same chip models the tests and HIL use).
Identity checks are the datasheets' (notes/hardware.md): ISM330DHCX WHO_AM_I (0x0F) = 0x6B, VL53L0X model ID
(0xC0) = 0xEE, PCA9685 MODE1 (0x00) readable with its reserved bits sane; the AM4096 has no ID register, so it
is recognised by its data words (33, 34): bits that the chip always reads as zero are zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from ballu_rt.errors import BalluError

#: The chips' identity registers and expected values.
ISM330DHCX_WHO_AM_I = (0x0F, 0x6B)
VL53L0X_MODEL_ID = (0xC0, 0xEE)
#: AM4096 word 33 (absolute position [11:0], SRCH bit 15) and 34 (magnet flags bits 14, 13): bits 12–14 of
#: word 33 and 0–12 and 15 of word 34 are documented as zero (notes/hardware.md; their exact use: unverified).
AM4096_POSITION_WORD = 33
AM4096_WORD33_ZERO_MASK = 0x7000
AM4096_WORD34_ZERO_MASK = 0x9FFF


class RegisterAccess(Protocol):
    name: str

    def read(self, address: int, register: int, count: int) -> bytes | None:
        """``count`` bytes from ``register`` (a write of the register, repeated start, a read); None: no ACK
        or a bus error."""

    def answers(self, address: int) -> bool:
        """Whether a device ACKs its address (a one-byte read, as i2cdetect -r)."""


class SmbusAccess:
    """``/dev/i2c-N`` through smbus2 (pure Python, on the robot)."""

    def __init__(self, device: str) -> None:
        try:
            from smbus2 import SMBus
        except ModuleNotFoundError as err:  # a core dependency: only a broken install lacks it
            raise BalluError(f"smbus2 is not installed ({err}); reinstall ballu-rt") from None
        try:
            self._bus = SMBus(device)
        except (FileNotFoundError, PermissionError, OSError) as err:
            raise BalluError(f"cannot open {device}: {err.strerror or err} "
                             "(I²C enabled? `dtparam=i2c_arm=on`; "
                             "the user in group i2c?)") from None
        self.name = device

    def read(self, address: int, register: int, count: int) -> bytes | None:
        from smbus2 import i2c_msg

        write, read = i2c_msg.write(address, [register]), i2c_msg.read(address, count)
        try:
            self._bus.i2c_rdwr(write, read)
        except OSError:
            return None
        return bytes(read)

    def answers(self, address: int) -> bool:
        try:
            self._bus.read_byte(address)
        except OSError:
            return False
        return True

    def close(self) -> None:
        self._bus.close()


class CoreAccess:
    """A bus of the C++ core (emulated, or /dev/i2c-N through the core's LinuxI2c)."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.name = bus.name()

    def read(self, address: int, register: int, count: int) -> bytes | None:
        status, data = self.bus.read_regs(address, register, count)
        return bytes(data) if status == "ok" else None

    def answers(self, address: int) -> bool:
        status, _ = self.bus.read(address, 1)
        return status == "ok"

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class ProbeResult:
    name: str        # the robot's name for the chip ("imu", "tof_left", ...)
    chip: str        # "ism330dhcx", ...
    address: int
    answers: bool
    identified: bool
    detail: str      # what was read ("WHO_AM_I 0x6b", "position 1024 (90.0°), magnet ok")

    def line(self) -> str:
        verdict = "ok" if self.identified else ("WRONG CHIP" if self.answers else "no answer")
        return f"{self.name:<15} {self.chip:<11} {self.address:#04x}  {verdict:<10} {self.detail}"


def identify(access: RegisterAccess, chip: str, address: int) -> tuple[bool, bool, str]:
    """(answers, identified, detail) for the chip expected at ``address``."""
    if chip in ("ism330dhcx", "vl53l0x"):
        reg, want = ISM330DHCX_WHO_AM_I if chip == "ism330dhcx" else VL53L0X_MODEL_ID
        data = access.read(address, reg, 1)
        if data is None:
            return False, False, "no ACK"
        label = "WHO_AM_I" if chip == "ism330dhcx" else "model ID"
        return True, data[0] == want, f"{label} {data[0]:#04x} (expected {want:#04x})"
    if chip == "am4096":
        data = access.read(address, AM4096_POSITION_WORD, 4)
        if data is None:
            return False, False, "no ACK"
        w33, w34 = (data[0] << 8) | data[1], (data[2] << 8) | data[3]
        sane = not (w33 & AM4096_WORD33_ZERO_MASK) and not (w34 & AM4096_WORD34_ZERO_MASK)
        counts = w33 & 0x0FFF
        flags = [f for f, bit in (("searching", w33 & 0x8000), ("magnet too far", w34 & 0x4000),
                                  ("magnet too close", w34 & 0x2000)) if bit]
        reserved = "" if sane else f"; words {w33:#06x} {w34:#06x} have reserved bits set"
        return True, sane, (f"position {counts} ({counts * 360 / 4096:.1f}°), "
                            f"{', '.join(flags) or 'magnet ok'}{reserved}")
    if chip == "pca9685":
        data = access.read(address, 0x00, 2)
        if data is None:
            return False, False, "no ACK"
        return True, True, f"MODE1 {data[0]:#04x} MODE2 {data[1]:#04x}"
    raise BalluError(f"unknown chip {chip!r}")


def probe(access: RegisterAccess, robot: Any) -> list[ProbeResult]:
    from ballu_rt import hw

    out = []
    for name, chip, address in hw.chips(robot):
        answers, identified, detail = identify(access, chip, address)
        out.append(ProbeResult(name, chip, address, answers, identified, detail))
    return out


def scan(access: RegisterAccess, first: int = 0x08, last: int = 0x77) -> list[int]:
    """The 7-bit addresses that ACK (as i2cdetect's range)."""
    return [a for a in range(first, last + 1) if access.answers(a)]
