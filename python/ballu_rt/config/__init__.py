"""Configuration files: YAML that remembers where every key came from."""

from ballu_rt.config.located_yaml import LocatedDict, LocatedList, load_yaml, parse_yaml

__all__ = ["LocatedDict", "LocatedList", "load_yaml", "parse_yaml"]
