"""The options every ``ballu-rt`` subcommand, node and benchmark spells the same way: one helper per concept.

    -n/--namespace NS     robot namespace, the bus /dev/shm/ballu.NS (default $BALLU_BUS)
    --robot ROBOT         robot file, name or path
    --set KEY=VALUE       a robot-file override (repeatable)
    --duration S          how long to run, in seconds
    --settle-s S          the settling window: walking metrics are taken after it, in seconds
    -o/--out PATH         where the results go (a file or a folder, as the command says)
    --seed N              one random start state / the seed everything random derives from
    --seeds N,N,...       several, comma-separated
    -q/--quiet            no progress bars; only warnings and errors on the terminal
    --version             the installed ballu-rt

Old spellings (``-b/--bus``, ``--override``, ``--duration-s``, ``--json FILE``, ``--starts``, a positional
robot or namespace, ...) still work, hidden from ``--help``, with a one-line deprecation note on stderr
(``deprecated``). ``tests/test_cli_arguments.py`` walks every parser and checks these options are the same
everywhere: flags, destination, type and help.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ballu_rt.config.cli_types import non_negative_float, positive_float, seed

__all__ = ["NOMINAL", "add_duration", "add_host", "add_key", "add_namespace", "add_out", "add_quiet",
           "add_robot", "add_seed", "add_seeds", "add_set", "add_settle", "add_version", "deprecated",
           "deprecated_positional", "key_value", "note", "seed_list", "version"]

NAMESPACE_ENV = "BALLU_BUS"
NOMINAL = "nominal"
"""In a ``--seeds`` list of start states: the nominal standing start (no random perturbation)."""

#: The help of each shared option (a command may add what its value means there, after these words).
HELP = {
    "namespace": "robot namespace: the bus /dev/shm/ballu.NAMESPACE (default: ",
    "robot": "robot file, name (config/robots/NAME.yaml) or path",
    "set": "override a robot-file parameter, e.g. --set pelvis.mass_kg=+6.4%% (repeatable)",
    "duration": "in seconds",
    "settle": "settling window in seconds: speed and height are measured after it",
    "out": "write",
    "seed": "random seed, an integer >= 0",
    "seeds": "comma-separated seeds",
    "quiet": "no progress bars; only warnings and errors on the terminal",
    "host": "the robot, HOST[:PORT]: through the sync link to its agent (`ballu-rt agent`, port ",
    "key": "the sync link's pre-shared key file (default: ",
}


def version() -> str:
    """The installed package's version (``ballu_rt.__version__``)."""
    import ballu_rt

    return str(ballu_rt.__version__)


def note(prog: str, text: str) -> None:
    """A one-line note on stderr (``PROG: note: ...``), e.g. a deprecated spelling or a clamped value."""
    print(f"{prog.split()[-1] if prog.startswith('python -m') else prog}: note: {text}", file=sys.stderr)


# -- deprecated spellings ------------------------------------------------------------------------------------
class _Alias(argparse.Action):
    """A hidden old spelling of ``target``: notes the deprecation, then does what ``target`` does."""

    def __init__(self, option_strings: Sequence[str], dest: str, target: argparse.Action, **_: Any) -> None:
        super().__init__(option_strings, target.dest, nargs=target.nargs, const=target.const,
                         default=argparse.SUPPRESS, type=target.type, choices=target.choices,
                         help=argparse.SUPPRESS, metavar=target.metavar)
        self.target = target

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        note(parser.prog, f"{option_string} is deprecated: use {'/'.join(self.target.option_strings)}")
        self.target(parser, namespace, values, option_string)


def deprecated(parser: argparse.ArgumentParser, target: argparse.Action, *old: str) -> None:
    """Accept ``old`` option strings for ``target`` (the action ``add_argument`` returned), hidden from
    ``--help``, with a deprecation note."""
    parser.add_argument(*old, action=_Alias, target=target)


class _PositionalAlias(argparse.Action):
    def __init__(self, option_strings: Sequence[str], dest: str, target: argparse.Action, **kw: Any) -> None:
        super().__init__(option_strings, dest, nargs="?", default=None, help=argparse.SUPPRESS,
                         metavar=kw.get("metavar"))
        self.target = target

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        setattr(namespace, self.dest, None)
        if values is None:
            return
        flag = self.target.option_strings[-1]
        note(parser.prog, f"the positional {self.target.dest.upper()} is deprecated: use {flag} {values}")
        self.target(parser, namespace, values, flag)


def deprecated_positional(parser: argparse.ArgumentParser, target: argparse.Action) -> None:
    """Accept the value of ``target`` (an option) also as an optional positional, with a deprecation note."""
    parser.add_argument(f"_positional_{target.dest}", action=_PositionalAlias, target=target,
                        metavar=target.dest.upper())


# -- types ---------------------------------------------------------------------------------------------------
def key_value(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` (an argparse ``type=``): both sides non-empty, stripped."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. pelvis.mass_kg=+6.4%), got {text!r}")
    return key.strip(), value.strip()


def seed_list(*, nominal: bool) -> Callable[[str], list[int | None]]:
    """A ``type=`` for comma-separated seeds (``0,1,2``); with ``nominal``, ``nominal`` may be one of them
    (the nominal standing start, None)."""

    def parse(text: str) -> list[int | None]:
        out: list[int | None] = []
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            if item == NOMINAL and nominal:
                out.append(None)
                continue
            try:
                out.append(seed(item))
            except argparse.ArgumentTypeError as err:
                also = f" or {NOMINAL!r}" if nominal else ""
                raise argparse.ArgumentTypeError(f"{err} (seeds are integers >= 0{also}, comma-separated, "
                                                 f"e.g. {'nominal,1,2' if nominal else '0,1,2'})") from None
        if not out:
            raise argparse.ArgumentTypeError(f"expected comma-separated seeds, got {text!r}")
        return out

    parse.__name__ = "seed_list_nominal" if nominal else "seed_list"
    return parse


class _SeedsAction(argparse.Action):
    """``--seeds 0,1,2``; the old space-separated ``--seeds 0 1 2`` works with a deprecation note."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        if len(values) > 1:
            note(parser.prog, f"space-separated {option_string} is deprecated: use {option_string} "
                              f"{','.join('nominal' if v is None else str(v) for vs in values for v in vs)}")
        setattr(namespace, self.dest, [v for vs in values for v in vs])


# -- the options ---------------------------------------------------------------------------------------------
def add_namespace(parser: argparse.ArgumentParser, default: str = "$BALLU_BUS", *,
                  env: bool = True) -> argparse.Action:
    """``-n/--namespace NS`` (old: ``-b/--bus``). ``default`` says in words what happens without one;
    with ``env`` the value of $BALLU_BUS is the default."""
    act = parser.add_argument("-n", "--namespace", metavar="NAMESPACE",
                              default=(os.environ.get(NAMESPACE_ENV) or None) if env else None,
                              help=f"{HELP['namespace']}{default})")
    deprecated(parser, act, "-b", "--bus")
    return act


def add_host(parser: argparse.ArgumentParser, default_port: int, what: str = "") -> argparse.Action:
    """``--host ROBOT[:PORT]`` and ``--key FILE``: run the command on the robot, through the sync link to
    its agent (``ballu_rt.supervisor.remote``; ``default_port``: ``ballu_rt.sync.AGENT_PORT``),
    authenticated with the link's key."""
    act = parser.add_argument("--host", metavar="ROBOT[:PORT]",
                              help=f"{HELP['host']}{default_port}){what}")
    add_key(parser)
    return act


def add_key(parser: argparse.ArgumentParser) -> argparse.Action:
    """``--key FILE``: the sync link's pre-shared key (``ballu_rt.sync.keys.default_key_path``)."""
    return parser.add_argument("--key", metavar="FILE", type=Path,
                               help=f"{HELP['key']}$BALLU_CONFIG_DIR/sync.key; as root "
                                    "/etc/ballu-rt/sync.key; else ~/.config/ballu-rt/sync.key)")


def add_robot(parser: argparse.ArgumentParser, default: str | None, *, what: str = "") -> argparse.Action:
    """``--robot ROBOT``: a name or a path (``ballu_rt.robot.load_robot``)."""
    tail = f" (default {default})" if default else " (required)"
    return parser.add_argument("--robot", default=default, required=default is None, metavar="ROBOT",
                               help=HELP["robot"] + (f"{what}" if what else "") + tail)


def add_set(parser: argparse.ArgumentParser, *, old: Sequence[str] = ("--override",),
            what: str = "") -> argparse.Action:
    """``--set KEY=VALUE`` (repeatable; old: ``--override``); the value is a list of (key, value)."""
    act = parser.add_argument("--set", action="append", type=key_value, default=[], metavar="KEY=VALUE",
                              help=HELP["set"] + (f"; {what}" if what else ""))
    if old:
        deprecated(parser, act, *old)
    return act


def add_duration(parser: argparse.ArgumentParser, default: float | None, what: str, *,
                 default_text: str | None = None, old: Sequence[str] = ("--duration-s",)) -> argparse.Action:
    """``--duration S``: seconds (> 0); ``what`` says of which clock, e.g. "simulated time";
    ``default_text`` what happens without it when ``default`` is None (e.g. "run until stopped")."""
    tail = f"default {default:g}" if default is not None else default_text
    act = parser.add_argument("--duration", type=positive_float, default=default, metavar="S",
                              help=f"{what}, {HELP['duration']}" + (f" ({tail})" if tail else ""))
    if old:
        deprecated(parser, act, *old)
    return act


def add_settle(parser: argparse.ArgumentParser, default: float) -> argparse.Action:
    """``--settle-s S``: the start transient left out of the walking metrics (``ballu_rt.analysis``)."""
    return parser.add_argument("--settle-s", type=non_negative_float, default=None, metavar="S",
                               help=f"{HELP['settle']} (default {default:g}, and at most half of a shorter "
                                    "run, with a note)")


def add_out(parser: argparse.ArgumentParser, what: str, *, kind: str = "DIR", required: bool = False,
            default: Any = None, old: Sequence[str] = ()) -> argparse.Action:
    """``-o/--out PATH``: where the command writes; ``what`` says what, e.g. "summary.json ... into DIR"."""
    from pathlib import Path

    if required and old:  # argparse would not count a value given by an old spelling: check it in the command
        raise ValueError("an --out with old spellings cannot be required=True")
    act = parser.add_argument("-o", "--out", type=Path, required=required, default=default, metavar=kind,
                              help=f"{HELP['out']} {what}")
    if old:
        deprecated(parser, act, *old)
    return act


def add_seed(parser: argparse.ArgumentParser, default: int | None, what: str) -> argparse.Action:
    """``--seed N``: one seed; ``what`` says what it chooses."""
    return parser.add_argument("--seed", type=seed, default=default, metavar="N",
                               help=f"{HELP['seed']}: {what}")


def add_seeds(parser: argparse.ArgumentParser, default: Sequence[int | None] | None, what: str, *,
              nominal: bool = False, old: Sequence[str] = ()) -> argparse.Action:
    """``--seeds N,N,...``: several seeds, comma-separated (with ``nominal``: 'nominal' is one too). A
    ``default`` of None leaves it to the library (``what`` then says what it is)."""
    shown = "" if default is None else \
        f" (default {','.join(NOMINAL if s is None else str(s) for s in default)})"
    kinds = f" and/or '{NOMINAL}'" if nominal else ""
    act = parser.add_argument("--seeds", type=seed_list(nominal=nominal), nargs="+", action=_SeedsAction,
                              default=None if default is None else list(default), metavar="N,N",
                              help=f"{HELP['seeds']}{kinds}: {what}{shown}")
    if old:
        deprecated(parser, act, *old)
    return act


def add_quiet(parser: argparse.ArgumentParser) -> argparse.Action:
    """``-q/--quiet``."""
    return parser.add_argument("-q", "--quiet", action="store_true", help=HELP["quiet"])


def add_version(parser: argparse.ArgumentParser) -> argparse.Action:
    """``--version``: ``ballu-rt X.Y.Z``."""
    return parser.add_argument("--version", action="version", version=f"ballu-rt {version()}")
