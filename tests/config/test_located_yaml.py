"""The YAML loader reports file, line and key for every kind of mistake."""

from __future__ import annotations

import pytest

from ballu_rt.config import LocatedDict, LocatedList, load_yaml, parse_yaml
from ballu_rt.errors import ConfigError

TEXT = """\
robot: ballu2
processes:
  - name: sim
    rate_hz: 1000
  - name: logger
    restart:
      policy: always
"""


def test_lines_and_keypaths_are_recorded() -> None:
    doc = parse_yaml(TEXT, "launch.yaml")
    assert isinstance(doc, LocatedDict)
    assert doc.where("robot") == ("launch.yaml", 1, "robot")
    procs = doc["processes"]
    assert isinstance(procs, LocatedList)
    assert procs.item_lines == [3, 5]
    restart = procs[1]["restart"]
    assert restart.where("policy") == ("launch.yaml", 7, "processes[1].restart.policy")


def test_duplicate_key_is_an_error_with_both_lines() -> None:
    with pytest.raises(ConfigError) as err:
        parse_yaml("a: 1\nb: 2\na: 3\n", "dup.yaml")
    assert err.value.line == 3 and err.value.key == "a"
    assert "first at line 1" in str(err.value)


def test_syntax_error_names_file_and_line() -> None:
    with pytest.raises(ConfigError) as err:
        parse_yaml("a: 1\nb: [1, 2\nc: 3\n", "bad.yaml")
    assert err.value.path == "bad.yaml" and err.value.line is not None
    assert str(err.value).startswith("bad.yaml:")


def test_unknown_and_missing_keys() -> None:
    doc = parse_yaml("name: x\nrat_hz: 5\n", "p.yaml")
    with pytest.raises(ConfigError, match=r"p.yaml:2: rat_hz: unknown key"):
        doc.check_keys({"name", "rate_hz"})
    with pytest.raises(ConfigError, match="missing required key 'module'"):
        parse_yaml("name: x\n").check_keys({"name", "module"}, required={"module"})


def test_get_typed() -> None:
    doc = parse_yaml("mass_kg: 1\nflag: true\nname: 3\n", "r.yaml")
    assert doc.get_typed("mass_kg", float) == 1.0
    with pytest.raises(ConfigError, match=r"r.yaml:2: flag: expected float, got bool"):
        doc.get_typed("flag", float)
    with pytest.raises(ConfigError, match=r"r.yaml:3: name: expected str"):
        doc.get_typed("name", str)
    assert doc.get_typed("absent", float, 2.5) == 2.5


def test_unreadable_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_yaml(tmp_path / "nope.yaml")
