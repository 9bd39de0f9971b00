"""Declared designs: a family's primary and secondary contrasts, fixed before its first online episode.

A family may declare its primary contrast (``value-random``: value against random, one-sided or two-sided),
its secondary contrasts (Holm-corrected across the declared set in Table 3) and the screening that chose its
tasks. The DAG writes the declared design with its hash (``online/{family}/design.json``) before any online job
of the family, every job takes it as input and records its hash, and a design that would change once episodes
of the family exist under another one (or under none) is refused, naming the family: a new family is the way
to change a design. Contrasts that were not declared are labelled exploratory.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ALTERNATIVES = ("two-sided", "greater")


class DesignChangedError(ValueError):
    """A declared design that differs from the one a family's existing episodes ran under."""


def contrasts(design: dict[str, Any]) -> dict[tuple[str, str], str]:
    """(a, b) -> role ("primary" or "secondary") of every declared contrast ``a-b``."""
    out: dict[tuple[str, str], str] = {}
    if design.get("primary"):
        out[tuple(design["primary"].split("-", 1))] = "primary"
    for c in design.get("secondary", []):
        out.setdefault(tuple(c.split("-", 1)), "secondary")
    return out


def design_record(settings: dict[str, Any]) -> dict[str, Any]:
    """The declared design as written: the family's settings it is a design of, and its hash."""
    from ..storage.identity import config_sha

    return {**settings, "design_sha": config_sha(settings)}


def episode_designs(family_dir: Path) -> dict[str, str | None]:
    """Every existing episode table of a family (``online/{family}/{server}/{task}/{strategy}.parquet``) and the
    hash of the design it ran under (None: under no declared design, or written before designs were recorded)."""
    from ..storage.identity import identity_of
    from ..storage.parquet import schema

    out: dict[str, str | None] = {}
    for path in sorted(family_dir.glob("*/*/*.parquet")):
        if path.name.endswith(".replans.parquet"):
            continue
        out[str(path)] = (identity_of(schema(path).metadata) or {}).get("design_sha")
    return out


def write_design(settings: dict[str, Any], out: str | Path) -> dict[str, Any]:
    """Write the family's declared design (``config.design_params``) with its hash to ``out``, refusing a
    design that differs from the one the family's existing episodes ran under."""
    from ..storage.atomic import atomic_outputs

    record = design_record(settings)
    out = Path(out)
    ran = {path: sha for path, sha in episode_designs(out.parent).items() if sha != record["design_sha"]}
    if ran:
        path, sha = next(iter(ran.items()))
        raise DesignChangedError(
            f"online family {settings['family']!r}: its declared design changed after {len(ran)} episode table(s) "
            f"ran under {'design ' + sha if sha else 'no declared design'} (e.g. {path}); a design is fixed once "
            f"its episodes exist: declare a new family to change it"
        )
    with atomic_outputs({"out": out}) as tmp:
        tmp["out"].write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record


def read_design(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())
