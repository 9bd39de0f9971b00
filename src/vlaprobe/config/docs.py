"""``config/README.md`` from the schema: every config key with its type, default and description, so the
documentation of the keys cannot drift from what is validated (a test compares the file with this output)."""

from __future__ import annotations

import json

from .schema import load_schema


def _type(sub: dict) -> str:
    if "enum" in sub:
        return " \\| ".join(f"`{v}`" for v in sub["enum"])
    if "const" in sub:
        return f"`{sub['const']}`"
    for key in ("oneOf", "anyOf"):
        if key in sub:
            return " or ".join(_type(s) for s in sub[key])
    t = sub.get("type", "")
    if t == "array" and "items" in sub:
        return f"list of {_type(sub['items'])}"
    if t == "object" and "additionalProperties" in sub and isinstance(sub["additionalProperties"], dict):
        return f"mapping to {_type(sub['additionalProperties'])}"
    return str(t)


def _rows(props: dict, prefix: str = "") -> list[tuple[str, str, str, str]]:
    rows = []
    for key, sub in props.items():
        name = f"{prefix}{key}"
        default = json.dumps(sub["default"]) if "default" in sub and sub["default"] not in ({}, None) else ""
        desc = " ".join(str(sub.get("description", "")).split())
        rows.append((name, _type(sub), default, desc))
        if sub.get("type") == "object" and "properties" in sub:
            rows += _rows(sub["properties"], f"{name}.")
        items = sub.get("items", {})
        if sub.get("type") == "array" and items.get("type") == "object" and "properties" in items:
            rows += _rows(items["properties"], f"{name}[].")
    return rows


def config_reference(schema: dict | None = None) -> str:
    """The Markdown reference of every config key (the content of ``config/README.md``)."""
    schema = schema or load_schema()
    lines = [
        "# Configuration keys",
        "",
        "Generated from `src/vlaprobe/config/schema.yaml` by `vlaprobe config-docs`; do not edit by hand. "
        "`config/config.yaml` is the CPU default, `config/paper.yaml` the paper's scale. A config is validated "
        "against the schema (defaults filled in) and then checked against LIBERO and the registries before any "
        "job runs: `vlaprobe check-config --config FILE`.",
        "",
        " ".join(str(schema.get("description", "")).split()),
        "",
        "| key | type | default | description |",
        "|---|---|---|---|",
    ]
    for name, typ, default, desc in _rows(schema["properties"]):
        cell = lambda s: s.replace("|", "\\|") if "\\|" not in s else s  # noqa: E731
        lines.append(f"| `{name}` | {typ} | {cell(f'`{default}`' if default else '')} | {cell(desc)} |")
    return "\n".join(lines) + "\n"
