"""The pre-shared key (ballu_rt.sync.keys, `ballu-rt sync keygen|check-key`): written atomically with mode
0600, never over an existing key without --force, in the configuration folder by default; checked as the
daemon checks it, one line per check."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from ballu_rt.cli import main
from ballu_rt.sync import keys
from ballu_rt.sync.keys import KeyFileError, check_key, default_key_path, read_key, write_key


def test_a_new_key_is_64_hex_digits_mode_0600(tmp_path: Path) -> None:
    old = os.umask(0)  # even with a umask that takes nothing away
    try:
        path = write_key(tmp_path / "new" / "sync.key")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    text = path.read_text()
    assert len(text) == 65 and text.endswith("\n") and bytes.fromhex(text.strip())
    assert len(read_key(path)) == 32 and read_key(path) != read_key(write_key(tmp_path / "other.key"))
    assert sorted(p.name for p in path.parent.iterdir()) == ["sync.key"]  # no temporary file left


def test_an_existing_key_is_kept_unless_forced(tmp_path: Path) -> None:
    path = write_key(tmp_path / "sync.key")
    before = path.read_bytes()
    with pytest.raises(KeyFileError, match=r"exists.*--force"):
        write_key(path)
    assert path.read_bytes() == before
    write_key(path, force=True)
    assert path.read_bytes() != before and stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(KeyFileError, match="is a folder"):
        write_key(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sync.key"]


def test_the_default_path_follows_the_configuration_folders(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("BALLU_CONFIG_DIR", f"{tmp_path}/a:{tmp_path}/b")
    assert default_key_path() == tmp_path / "a" / "sync.key"
    monkeypatch.delenv("BALLU_CONFIG_DIR")
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    assert default_key_path() == Path("/etc/ballu-rt/sync.key")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert default_key_path() == tmp_path / "xdg" / "ballu-rt" / "sync.key"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_key_path() == tmp_path / "home" / ".config" / "ballu-rt" / "sync.key"


def verdicts(path: Path, owner_uid: int | None = None) -> list[tuple[bool, str]]:
    return [(c.ok, c.what) for c in check_key(path, owner_uid)]


def test_check_key_passes_a_good_key_in_either_mode(tmp_path: Path) -> None:
    path = write_key(tmp_path / "sync.key")
    assert verdicts(path) == [(True, "regular file"), (True, "mode"), (True, "owner"), (True, "contents")]
    path.chmod(0o400)
    assert all(ok for ok, _ in verdicts(path))
    path.chmod(0o600)
    path.write_text("AB" * 32)  # upper case, no newline: still a key
    assert all(ok for ok, _ in verdicts(path))


@pytest.mark.parametrize(("contents", "mode"), [
    (b"ab" * 31 + b"\n", 0o600), (b"zz" * 32 + b"\n", 0o600), (b"ab" * 32 + b"\n\n", 0o600), (b"", 0o600),
    (b"ab" * 32 + b"\nab\n", 0o600), (b"ab" * 2048, 0o600), (b"ab" * 32 + b"\n", 0o644),
    (b"ab" * 32 + b"\n", 0o640), (b"ab" * 32 + b"\n", 0o700),
])
def test_check_key_fails_what_the_daemon_refuses(tmp_path: Path, contents: bytes, mode: int) -> None:
    path = tmp_path / "sync.key"
    path.write_bytes(contents)
    path.chmod(mode)
    failed = [what for ok, what in verdicts(path) if not ok]
    assert failed == (["mode"] if mode != 0o600 else ["contents"])
    with pytest.raises(KeyFileError, match=failed[0]):
        read_key(path)


def test_check_key_on_the_wrong_owner_a_link_a_folder_a_missing_file(tmp_path: Path) -> None:
    path = write_key(tmp_path / "sync.key")
    wrong = [c for c in check_key(path, owner_uid=os.geteuid() + 4242) if not c.ok]
    assert [c.what for c in wrong] == ["owner"] and "chown" in wrong[0].text
    link = tmp_path / "link.key"
    link.symlink_to(path)
    assert verdicts(link) == [(False, "regular file")]
    assert verdicts(tmp_path) == [(False, "regular file")]
    missing = check_key(tmp_path / "none.key")
    assert len(missing) == 1 and not missing[0].ok and "keygen" in missing[0].text


def test_keygen_and_check_key_commands(tmp_path: Path, capsys, monkeypatch) -> None:
    path = tmp_path / "k" / "sync.key"
    assert main(["sync", "keygen", "--out", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"wrote a new sync key to {path} (mode 0600)" in out
    assert f"scp {path} " in out and "&& ssh HOST chmod 600" in out
    assert main(["sync", "keygen", "--out", str(path)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["sync", "keygen", "--out", str(path), "--force", "-q"]) == 0
    assert capsys.readouterr().out == ""
    monkeypatch.setenv("BALLU_CONFIG_DIR", str(tmp_path / "conf"))
    assert main(["sync", "keygen", "-q"]) == 0 and (tmp_path / "conf" / "sync.key").is_file()

    assert main(["sync", "check-key", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all(line.startswith("ok") for line in lines), lines
    path.chmod(0o644)
    assert main(["sync", "check-key", str(path)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["ok", "FAIL", "ok", "ok"], lines
    assert "chmod 600" in lines[1]
    assert main(["sync", "check-key", str(path), "-q"]) == 1
    assert len(capsys.readouterr().out.splitlines()) == 1  # only the failure
    assert main(["sync", "check-key", str(tmp_path / "none")]) == 1


def test_the_key_text_is_hex_and_a_newline() -> None:
    assert keys.key_text(bytes(range(32))) == bytes(range(32)).hex().encode() + b"\n"
    with pytest.raises(ValueError):
        write_key("/nonexistent/x", key=b"short")
