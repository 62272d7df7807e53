"""The sync link's pre-shared key: 32 random bytes, stored as 64 hex digits and a newline, mode 0600.

Both hosts hold the same key file (``ballu-rt sync keygen`` on one, then copied to the other); the daemon
refuses a key file anyone but its owner may read, or one that is not exactly a key — ``check_key`` runs the
same checks, one verdict per check.

Where a new key goes by default (``default_key_path``), following ``ballu_rt.config.paths``: the first folder
of ``$BALLU_CONFIG_DIR``; else, for root, ``/etc/ballu-rt`` (the robot's configuration folder); else
``$XDG_CONFIG_HOME/ballu-rt`` (``~/.config/ballu-rt``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import secrets
import stat
from pathlib import Path

from ballu_rt.config.paths import CONFIG_DIR_ENV, SYSTEM_CONFIG_DIR
from ballu_rt.errors import BalluError

KEY_BYTES = 32
KEY_FILE_NAME = "sync.key"
#: The modes the daemon accepts: read (and write) for the owner only.
ALLOWED_MODES = (0o600, 0o400)
_KEY_TEXT = re.compile(rb"[0-9a-fA-F]{64}\r?\n?")
#: A key file is 65 bytes; read a little more to tell "too long" from "a key".
_READ_LIMIT = 4096


class KeyFileError(BalluError):
    """A key file that cannot be written or read."""


def default_key_path() -> Path:
    """Where ``ballu-rt sync keygen`` writes without ``--out`` (see the module docstring)."""
    dirs = [p for p in os.environ.get(CONFIG_DIR_ENV, "").split(":") if p]
    if dirs:
        return Path(dirs[0]) / KEY_FILE_NAME
    if os.geteuid() == 0:
        return SYSTEM_CONFIG_DIR / KEY_FILE_NAME
    config_home = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(config_home) / "ballu-rt" / KEY_FILE_NAME


def key_text(key: bytes) -> bytes:
    return key.hex().encode() + b"\n"


def write_key(path: str | os.PathLike[str], *, force: bool = False, key: bytes | None = None) -> Path:
    """Write a new key (``secrets.token_bytes``) to ``path``, atomically and never readable by others: made
    with mode 0600 under a temporary name (``O_CREAT | O_EXCL``), then linked (or, with ``force``, renamed)
    into place, so an existing key is never half-overwritten and, without ``force``, never replaced. Missing
    parent folders are made with mode 0700. The path written."""
    path = Path(path)
    key = secrets.token_bytes(KEY_BYTES) if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"a key is {KEY_BYTES} bytes, got {len(key)}")
    if path.is_dir():
        raise KeyFileError(f"{path} is a folder: give the key file's path (e.g. {path / KEY_FILE_NAME})")
    if path.exists() and not force:
        raise KeyFileError(f"{path} exists: keep it, or replace it with --force (then copy the new key to "
                           "the other host too)")
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as err:
        raise KeyFileError(f"cannot make the folder {path.parent}: {err.strerror or err}") from None
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    except OSError as err:
        raise KeyFileError(f"cannot write {path}: {err.strerror or err}") from None
    try:
        try:
            os.fchmod(fd, 0o600)  # a umask cannot have taken more than group and others; be exact anyway
            os.write(fd, key_text(key))
            os.fsync(fd)
        finally:
            os.close(fd)
        if force:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)   # fails if the name was taken meanwhile: never replaces a key
            except FileExistsError:
                raise KeyFileError(f"{path} exists: keep it, or replace it with --force") from None
            except OSError:          # a file system without hard links
                if path.exists():
                    raise KeyFileError(f"{path} exists: keep it, or replace it with --force") from None
                os.rename(tmp, path)
    except OSError as err:
        raise KeyFileError(f"cannot write {path}: {err.strerror or err}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    with contextlib.suppress(OSError):  # the rename itself, durable
        dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    return path


@dataclasses.dataclass(frozen=True)
class Check:
    ok: bool
    what: str     # "regular file", "mode", "owner", "contents"
    text: str     # the verdict, with the fix when it failed

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'}  {self.what}: {self.text}"


def _user(uid: int) -> str:
    try:
        import pwd

        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except (KeyError, ImportError):
        return f"uid {uid}"


def check_key(path: str | os.PathLike[str], owner_uid: int | None = None) -> list[Check]:
    """The daemon's checks of a key file, in order: a regular file (not a link, folder or device), mode 0600
    or 0400, owned by ``owner_uid`` (default: the caller: the user the daemon runs as), exactly 64 hex digits
    (and a newline). A check that cannot be made (the file is missing) ends the list."""
    path = Path(path)
    owner_uid = os.geteuid() if owner_uid is None else owner_uid
    try:
        st = os.lstat(path)
    except OSError as err:
        return [Check(False, "regular file", f"{path}: {err.strerror or err} (ballu-rt sync keygen --out "
                                             f"{path})")]
    if stat.S_ISLNK(st.st_mode):
        return [Check(False, "regular file", f"{path} is a symbolic link (to {os.readlink(path)}): the "
                                             "daemon opens the key itself, not through a link")]
    if not stat.S_ISREG(st.st_mode):
        return [Check(False, "regular file", f"{path} is not a regular file")]
    out = [Check(True, "regular file", str(path))]
    mode = stat.S_IMODE(st.st_mode)
    if mode in ALLOWED_MODES:
        out.append(Check(True, "mode", f"{mode:04o}"))
    else:
        out.append(Check(False, "mode", f"{mode:04o}: only its owner may read it (chmod 600 {path})"))
    if st.st_uid == owner_uid:
        out.append(Check(True, "owner", _user(st.st_uid)))
    else:
        out.append(Check(False, "owner", f"{_user(st.st_uid)}, not {_user(owner_uid)}, who runs the daemon "
                                         f"(chown {owner_uid} {path})"))
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        try:
            data = os.read(fd, _READ_LIMIT)
        finally:
            os.close(fd)
    except OSError as err:
        out.append(Check(False, "contents", f"cannot read it: {err.strerror or err}"))
        return out
    if _KEY_TEXT.fullmatch(data):
        out.append(Check(True, "contents", f"{2 * KEY_BYTES} hex digits"))
    else:
        size = "is too long" if len(data) >= _READ_LIMIT else f"is {len(data)} bytes" if data else "is empty"
        out.append(Check(False, "contents", f"expected {2 * KEY_BYTES} hex digits and a newline; the file "
                                            f"{size} (a new key: ballu-rt sync keygen --force)"))
    return out


def read_key(path: str | os.PathLike[str], owner_uid: int | None = None) -> bytes:
    """The 32 key bytes of a key file that passes every ``check_key``; else a BalluError naming the first
    failure."""
    for check in check_key(path, owner_uid):
        if not check.ok:
            raise KeyFileError(f"{path}: {check.what}: {check.text}")
    with open(path, "rb") as f:
        return bytes.fromhex(f.read(_READ_LIMIT).decode("ascii").strip())
