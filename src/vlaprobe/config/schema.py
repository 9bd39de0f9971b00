"""Config loading: the JSON schema (package data beside this module), defaults filled in, and one
error type. ``validate_config`` then runs the semantic checks (``checks``): the Snakefile and the CLI call it alike."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import jsonschema
import yaml

SCHEMA_PATH = Path(__file__).resolve().with_name("schema.yaml")  # shipped as package data


class ConfigError(ValueError):
    """A configuration that fails the schema or names something that does not exist."""


def _is_integer(checker, instance) -> bool:
    """An integer is an int, never a float: JSON Schema's own rule (2.0 is an integer) would coerce a config's
    ``2.0`` silently where an integer count or seed is meant."""
    return isinstance(instance, int) and not isinstance(instance, bool)


def _with_defaults(validator_class):
    validate_props = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_props(validator, properties, instance, schema)

    checker = validator_class.TYPE_CHECKER.redefine("integer", _is_integer)
    return jsonschema.validators.extend(validator_class, {"properties": set_defaults}, type_checker=checker)


def _key(path: list) -> str:
    return (
        ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in path).replace(".[", "[") or "(top level)"
    )


def _reason(error: jsonschema.ValidationError) -> str:
    """A schema error's message; for ``oneOf``/``anyOf`` ("is not valid under any of the given schemas") the
    reason of the alternative that came closest (a list's non-unique entries, an empty list, ...)."""
    if error.validator in ("oneOf", "anyOf") and error.context:
        by_branch: dict = {}
        for e in error.context:
            by_branch.setdefault(e.relative_schema_path[0], []).append(e)
        # the alternative of the instance's own type (its errors include no type error) says what is wrong
        own = [
            errs for errs in by_branch.values() if not any(e.validator == "type" and not e.path for e in errs)
        ]
        own.sort(key=lambda errs: any(e.validator in ("const", "enum") for e in errs))  # a bound over a name
        near = own[0] if own else list(error.context)
        return jsonschema.exceptions.best_match(near).message
    return error.message


def check_finite(config, path: list | None = None) -> None:
    """Every number of a config is finite: NaN and infinity pass JSON Schema's bounds (every comparison with
    NaN is false) and would fail a job later, or silently change a result."""
    path = path or []
    if isinstance(config, float) and not math.isfinite(config):
        raise ConfigError(f"{_key(path)}: {config} is not a finite number")
    if isinstance(config, dict):
        for k, v in config.items():
            check_finite(v, [*path, k])
    elif isinstance(config, list):
        for i, v in enumerate(config):
            check_finite(v, [*path, i])


class _StrictLoader(yaml.SafeLoader):
    """Safe YAML that refuses a key given twice in one mapping (PyYAML silently keeps the last one)."""


def _unique_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict = {}
    for key_node, _ in node.value:
        if (
            key_node.tag == "tag:yaml.org,2002:merge"
        ):  # `<<: *anchor`: merged keys may be overridden, as YAML says
            continue
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise ConfigError(
                f"line {line}: key {key!r} given twice in one mapping (first on line {seen[key]})"
            )
        seen[key] = line
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def load_yaml(path: str | Path) -> dict:
    """A YAML config file, refusing duplicate keys; syntax errors name the file and line."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.load(p.read_text(), Loader=_StrictLoader)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{p}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    return data or {}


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
    check_finite(cfg)
    schema = schema or load_schema()
    validator = _with_defaults(jsonschema.Draft202012Validator)(schema)
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        problems = "; ".join(f"{_key(list(e.absolute_path))}: {_reason(e)}" for e in errors)
        raise ConfigError(f"{problems} (the schema: vlaprobe/config/schema.yaml; keys in config/README.md)")
    return cfg
