"""The sync daemon on the bus: ``ballu-syncd`` (C++, cpp/include/ballu/sync/daemon.hpp), started like a node.

    python -m ballu_rt.nodes.syncd --from config/hil-offboard-robot.yaml      # the file's `sync:` section
    python -m ballu_rt.nodes.syncd -n robot --listen 0.0.0.0:7447 --key /etc/ballu-rt/sync.key \\
        --send imu,tof,joint_enc,servo_cmd --recv knee_cmd,teleop

``--from FILE`` reads a launch file's ``sync:`` section, or a sync file (``ballu_rt.sync.config``: role,
address, key, the channels up and down, heartbeat, reconnect), checked with located errors, and turns it into
the daemon's options; options given after it override the file's (``--connect HOST:PORT``, ``--key FILE``).
Without ``--from`` the options go to the daemon as they are (``ballu-syncd`` lists them on an error): e.g.
``--recv events=robot_events`` (the peer's ``events`` into the local ``robot_events``; a ``sync:`` entry
``{events: robot_events}`` gives the same), ``--control-socket PATH`` (the robot: relay control sessions to
the agent on that Unix socket; without channels the daemon is control-only), ``--spin-us N``.

This module then replaces itself with the installed program (``os.execv``: the supervisor's pid, signals and
output are the daemon's own). The daemon writes its heartbeat (``node_<name>``, $BALLU_NODE) and the ``link``
channel, mirrors the channels this host sends and receives, and reconnects with backoff.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence


def daemon_args(path: str) -> list[str]:
    """The daemon's options for the ``sync:`` configuration in ``path``."""
    from ballu_rt.sync.config import format_address, load_sync

    cfg = load_sync(path)
    host, port = cfg.address
    out = ["--listen" if cfg.role == "robot" else "--connect", format_address(host, port),
           "--key", str(cfg.key_file), "--heartbeat-s", repr(cfg.heartbeat_s),
           "--link-timeout-s", repr(cfg.peer_timeout_s), "--backoff-s", repr(cfg.backoff_s),
           "--backoff-max-s", repr(cfg.backoff_max_s)]
    if cfg.sends:
        out += ["--send", ",".join(cfg.sends)]
    if cfg.receives:
        out += ["--recv", ",".join(cfg.recv_args())]  # wire=local for a renamed channel
    if cfg.namespace and "BALLU_BUS" not in os.environ:
        out = ["-n", cfg.namespace, *out]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from ballu_rt.bus.binaries import binary
    from ballu_rt.bus.errors import BusError
    from ballu_rt.errors import BalluError

    args = list(sys.argv[1:] if argv is None else argv)
    if "--from" in args:
        i = args.index("--from")
        if i + 1 >= len(args):
            print("syncd: error: --from needs a file (a launch file with a sync: section, or a sync file)",
                  file=sys.stderr)
            return 2
        try:
            args = [*args[:i], *daemon_args(args[i + 1]), *args[i + 2:]]
        except BalluError as err:
            print(f"syncd: error: {err}", file=sys.stderr)
            return 2
    try:
        path = binary("ballu-syncd")
    except BusError as err:
        print(f"syncd: error: {err}", file=sys.stderr)
        return 2
    os.execv(path, [str(path), *args])
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
