"""The sync daemon on the bus: ``ballu-syncd`` (C++, cpp/include/ballu/sync/daemon.hpp), started like a node.

    python -m ballu_rt.nodes.syncd -n robot --listen 0.0.0.0:7447 --key /etc/ballu-rt/sync.key \\
        --send imu,tof,joint_enc,servo_cmd,events --recv knee_cmd,teleop
    python -m ballu_rt.nodes.syncd -n ws --connect robot.local:7447 --key ~/.config/ballu-rt/sync.key \\
        --send knee_cmd,teleop --recv imu,tof,joint_enc,servo_cmd,events

This module only replaces itself with the installed program (``os.execv``: the supervisor's pid, signals and
output are the daemon's own). The daemon writes its heartbeat (``node_<name>``, $BALLU_NODE) and the ``link``
channel, mirrors ``--send`` channels to the peer and ``--recv`` channels from it, and reconnects with backoff;
``ballu-syncd --help`` lists every option.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    from ballu_rt.bus.binaries import binary
    from ballu_rt.bus.errors import BusError

    try:
        path = binary("ballu-syncd")
    except BusError as err:
        print(f"syncd: error: {err}", file=sys.stderr)
        return 2
    args = list(sys.argv[1:] if argv is None else argv)
    os.execv(path, [str(path), *args])
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
