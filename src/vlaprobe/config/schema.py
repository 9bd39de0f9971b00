"""Config loading: the JSON schema (package data beside this module), defaults filled in, and one
error type. ``validate_config`` then runs the semantic checks (``checks``): the Snakefile and the CLI call it alike."""

from __future__ import annotations

import copy
from pathlib import Path

import jsonschema
import yaml



SCHEMA_PATH = Path(__file__).resolve().with_name("schema.yaml")  # shipped as package data


class ConfigError(ValueError):
    """A configuration that fails the schema or names something that does not exist."""


def _with_defaults(validator_class):
    validate_props = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_props(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def load_schema(path: str | Path | None = None) -> dict:
    p = Path(path) if path else SCHEMA_PATH
    if not p.exists():
        raise ConfigError(f"config schema not found at {p}")
    return yaml.safe_load(p.read_text())


def apply_schema(config: dict, schema: dict | None = None) -> dict:
    """A copy of ``config`` validated against the schema, defaults filled in; every violation in one error."""
    if not isinstance(config, dict):
        raise ConfigError(f"a config must be a mapping, got {type(config).__name__}")
    cfg = copy.deepcopy(config)
    schema = schema or load_schema()
    validator = _with_defaults(jsonschema.Draft202012Validator)(schema)
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(e.absolute_path))
    if errors:
        lines = []
        for e in errors:
            where = ".".join(str(p) for p in e.absolute_path) or "(top level)"
            lines.append(f"  {where}: {e.message}")
        raise ConfigError("config does not match the schema (vlaprobe/config/schema.yaml; keys in config/README.md):\n"
                          + "\n".join(lines))
    return cfg
