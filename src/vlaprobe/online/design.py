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


# What a design's hash leaves out: a note about how the tasks were chosen, not what is tested.
NOT_HASHED = ("chosen_by",)


def design_record(settings: dict[str, Any]) -> dict[str, Any]:
    """The declared design as written: the family's settings it is a design of, and its hash (of everything
    but the ``chosen_by`` note)."""
    from ..storage.identity import config_sha

    return {**settings, "design_sha": config_sha({k: v for k, v in settings.items() if k not in NOT_HASHED})}


def episode_designs(family_dir: Path) -> dict[str, dict[str, Any] | None]:
    """Every existing episode table of a family (``online/{family}/{server}/{task}/{strategy}.parquet``) and the
    design record it ran under (None: under no declared design, or written before designs were recorded)."""
    from ..storage.identity import identity_of
    from ..storage.parquet import schema

    out: dict[str, dict[str, Any] | None] = {}
    for path in sorted(family_dir.glob("*/*/*.parquet")):
        if path.name.endswith(".replans.parquet"):
            continue
        out[str(path)] = (identity_of(schema(path).metadata) or {}).get("design")
    return out


def write_design(settings: dict[str, Any], out: str | Path) -> dict[str, Any]:
    """Write the family's declared design (``config.design_params``) with its hash to ``out``, refusing a
    design that differs from the one the family's existing episodes ran under, naming what changed."""
    from ..storage.atomic import atomic_outputs

    record = design_record(settings)
    out = Path(out)
    ran = {
        path: old
        for path, old in episode_designs(out.parent).items()
        if (old or {}).get("design_sha") != record["design_sha"]
    }
    if ran:
        path, old = next(iter(ran.items()))
        if old is None:
            what = "no declared design"
        else:
            changed = sorted(
                k
                for k in set(old) | set(record)
                if k not in (*NOT_HASHED, "design_sha") and old.get(k) != record.get(k)
            )
            what = (
                "another design ("
                + "; ".join(f"{k}: {old.get(k)!r} -> {record.get(k)!r}" for k in changed)
                + ")"
            )
        raise DesignChangedError(
            f"online family {settings['family']!r}: its declared design changed after {len(ran)} episode table(s) "
            f"ran under {what} (e.g. {path}); a design is fixed once its episodes exist: declare a new family to "
            f"change it"
        )
    with atomic_outputs({"out": out}) as tmp:
        tmp["out"].write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record


def read_design(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())
