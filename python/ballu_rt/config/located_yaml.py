"""YAML loading that keeps file, line and key path, so that a bad value is reported where it is.

PyYAML silently keeps the last of two equal keys; here a duplicate key is an error, since in a robot or launch
file it almost always hides a typo.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ballu_rt.errors import ConfigError


class LocatedDict(dict):
    """A mapping from a YAML file that knows the line of each key and its own key path."""

    path: str
    keypath: str
    line: int
    key_lines: dict[str, int]

    def where(self, key: str | None = None) -> tuple[str, int, str]:
        """(file, line, dotted key) of ``key`` (or of this mapping)."""
        line = self.key_lines.get(key, self.line) if key is not None else self.line
        return self.path, line, self.child_path(key) if key is not None else self.keypath

    def child_path(self, key: str) -> str:
        return f"{self.keypath}.{key}" if self.keypath else str(key)

    def error(self, key: str | None, message: str) -> ConfigError:
        path, line, keypath = self.where(key)
        return ConfigError(message, path=path, line=line, key=keypath or None)

    def check_keys(self, allowed: set[str] | frozenset[str], required: set[str] | frozenset[str] = frozenset()
                   ) -> None:
        """Reject unknown keys (typos) and missing required keys, naming the first offender."""
        for key in self:
            if key not in allowed:
                hint = ", ".join(sorted(allowed))
                raise self.error(key, f"unknown key (expected one of: {hint})")
        for key in sorted(required):
            if key not in self:
                raise self.error(None, f"missing required key '{self.child_path(key)}'")

    def get_typed(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        """``self[key]`` checked against ``kind`` (ints are accepted where floats are asked for)."""
        if key not in self:
            if default is ...:
                raise self.error(None, f"missing required key '{self.child_path(key)}'")
            return default
        value = self[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise self.error(key, f"expected {names}, got {type(value).__name__} {value!r}")
        return value


class LocatedList(list):
    """A sequence from a YAML file that knows the line of each item."""

    path: str
    keypath: str
    line: int
    item_lines: list[int]

    def error(self, index: int | None, message: str) -> ConfigError:
        line = self.item_lines[index] if index is not None else self.line
        key = f"{self.keypath}[{index}]" if index is not None else self.keypath
        return ConfigError(message, path=self.path, line=line, key=key or None)


def _make_loader(path: str) -> type[yaml.SafeLoader]:
    class Loader(yaml.SafeLoader):
        pass

    def construct(loader: yaml.SafeLoader, node: yaml.Node, keypath: str) -> Any:
        if isinstance(node, yaml.MappingNode):
            loader.flatten_mapping(node)
            out = LocatedDict()
            out.path, out.keypath, out.line, out.key_lines = path, keypath, node.start_mark.line + 1, {}
            for key_node, value_node in node.value:
                key = loader.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                if not isinstance(key, str | int | float | bool):
                    raise ConfigError("mapping keys must be scalars", path=path, line=line,
                                      key=keypath or None)
                if key in out:
                    raise ConfigError(f"duplicate key (first at line {out.key_lines[key]})", path=path,
                                      line=line, key=out.child_path(str(key)))
                out[key] = construct(loader, value_node, out.child_path(str(key)))
                out.key_lines[key] = line
            return out
        if isinstance(node, yaml.SequenceNode):
            seq = LocatedList()
            seq.path, seq.keypath, seq.line = path, keypath, node.start_mark.line + 1
            seq.item_lines = []
            for i, item in enumerate(node.value):
                seq.append(construct(loader, item, f"{keypath}[{i}]"))
                seq.item_lines.append(item.start_mark.line + 1)
            return seq
        return loader.construct_object(node, deep=True)

    def construct_document(self: yaml.SafeLoader, node: yaml.Node) -> Any:
        return construct(self, node, "")

    Loader.construct_document = construct_document  # type: ignore[method-assign]
    return Loader


def parse_yaml(text: str, path: str = "<string>") -> Any:
    """Parse YAML text into LocatedDict / LocatedList / scalars; syntax errors become ConfigError."""
    try:
        return yaml.load(text, Loader=_make_loader(path))  # a SafeLoader subclass
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(f"YAML syntax error: {err.problem or err}", path=path, line=line) from None
    except yaml.YAMLError as err:
        raise ConfigError(f"YAML error: {err}", path=path) from None


def load_yaml(path: str | Path) -> Any:
    """Load a YAML file; an unreadable file is a ConfigError naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror}", path=str(path)) from None
    return parse_yaml(text, str(path))
