"""`ballu-rt sync keygen|check-key|config`: the sync link's pre-shared key and the daemon's configuration.

    ballu-rt sync keygen                     # a new key in the configuration folder (mode 0600)
    ballu-rt sync keygen --out k.key --force # elsewhere; replace an existing one
    ballu-rt sync check-key /etc/ballu-rt/sync.key   # the daemon's checks, one line each (1: one failed)
    ballu-rt sync config onboard.yaml        # the JSON ballu-syncd reads, from a launch file's sync: section

Exit status: 0, or 1 when a key check fails; 2 for an error (a key that exists, a bad configuration).
"""

from __future__ import annotations

import argparse
import os
import sys

from ballu_rt.config.cli_options import add_namespace, add_out, add_quiet
from ballu_rt.config.cli_types import non_negative_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sync", help="the sync link: its pre-shared key and the daemon's configuration")
    sync_sub = p.add_subparsers(dest="sync_command", metavar="ACTION", required=True)

    text = "write a new pre-shared key (32 random bytes as 64 hex digits, mode 0600)"
    q = sync_sub.add_parser("keygen", help=text, description=text)
    add_out(q, "the key to PATH (default: $BALLU_CONFIG_DIR/sync.key; as root /etc/ballu-rt/sync.key; else "
               "~/.config/ballu-rt/sync.key)", kind="PATH")
    q.add_argument("--force", action="store_true", help="replace an existing key file")
    add_quiet(q)
    q.set_defaults(func=_keygen)

    text = "check a key file as the daemon does: a regular file, mode 0600 or 0400, its owner, 64 hex digits"
    q = sync_sub.add_parser("check-key", help=text, description=text)
    q.add_argument("path", metavar="PATH", help="the key file")
    q.add_argument("--owner-uid", type=non_negative_int, default=None,
                   help="the user the daemon runs as (default: you)")
    add_quiet(q)
    q.set_defaults(func=_check_key)

    text = "the JSON the sync daemon reads, from a launch file's sync: section or a sync file"
    q = sync_sub.add_parser("config", help=text, description=text)
    q.add_argument("config", metavar="FILE", help="a launch file (name or path) or a sync file such as "
                                                   "config/sync.yaml")
    add_namespace(q, "the launch file's; a sync file's: the daemon's -n", env=False)
    add_out(q, "the JSON to PATH (default: standard output)", kind="PATH")
    add_quiet(q)
    q.set_defaults(func=_config)


def _keygen(args: argparse.Namespace) -> int:
    from ballu_rt.sync.keys import default_key_path, write_key

    path = write_key(args.out if args.out is not None else default_key_path(), force=args.force)
    if not args.quiet:
        where = os.path.abspath(path)
        print(f"wrote a new sync key to {where} (mode 0600)")
        print("copy it to the other host (the same key on both ends, owned there by the daemon's user):")
        print(f"  scp {where} HOST:/etc/ballu-rt/sync.key && ssh HOST chmod 600 /etc/ballu-rt/sync.key")
    return 0


def _check_key(args: argparse.Namespace) -> int:
    from ballu_rt.sync.keys import check_key

    checks = check_key(args.path, args.owner_uid)
    for check in checks:
        if not (args.quiet and check.ok):
            print(check.line())
    return 0 if all(c.ok for c in checks) and len(checks) == 4 else 1


def _config(args: argparse.Namespace) -> int:
    from ballu_rt.config.paths import resolve_config_path
    from ballu_rt.sync.config import load_sync

    cfg = load_sync(resolve_config_path(args.config, ".yaml", "launch or sync file"))
    text = cfg.to_daemon_json(args.namespace)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        if not args.quiet:
            print(f"wrote {args.out}: {cfg.summary()}", file=sys.stderr)
    return 0
