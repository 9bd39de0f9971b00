"""What an artifact is, written into it and checked by every reader.

Each artifact the DAG writes carries an identity record: the keys a reader asks for (suite, task, block,
backbone, layer, target, split, seed, ...) and ``config_sha``, a hash of the effective config section the job
that wrote it depended on (its job settings). A reader compares the record with what it was asked for and
refuses a mismatch naming the file and the field, so that a file copied to another artifact's path, or one
written under other settings, is never read as the artifact its path names.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

IDENTITY_KEY = "vlaprobe.identity"


class IdentityError(ValueError):
    """An artifact that is not the one its reader asked for (another task, backbone, probe, gamma, ...)."""


def _plain(obj: Any) -> Any:
    """``obj`` as JSON-able values with every mapping's keys sorted (tuples as lists)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(obj[k]) for k in sorted(obj, key=str)}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    return obj


def config_sha(section: Any) -> str:
    """A 16-hex-digit hash of a config section or job settings: equal for equal content, however ordered."""
    blob = json.dumps(_plain(section), sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def identity_metadata(identity: Mapping[str, Any]) -> dict[str, str]:
    """File metadata (Parquet key-value) holding an identity record."""
    return {IDENTITY_KEY: json.dumps(_plain(identity), sort_keys=True)}


def identity_of(metadata: Mapping[bytes | str, bytes | str] | None) -> dict[str, Any] | None:
    """The identity record in a file's metadata, None where it has none (a file rewritten by another tool)."""
    if not metadata:
        return None
    for key in (IDENTITY_KEY, IDENTITY_KEY.encode()):
        if key in metadata:
            raw = metadata[key]
            try:
                return json.loads(raw.decode() if isinstance(raw, bytes) else raw)
            except ValueError:
                return None
    return None


def check_identity(
    where: str | Path,
    identity: Mapping[str, Any] | None,
    expect: Mapping[str, Any],
    source: str = "was asked for",
) -> None:
    """Refuse ``identity`` unless every field of ``expect`` has the expected value (fields the record lacks,
    and expectations of None, are not checked). The error names the file, the field and both values."""
    if identity is None:
        return
    for field, want in expect.items():
        if want is None or field not in identity:
            continue
        got = identity[field]
        if _plain(got) != _plain(want):
            shown = lambda v: (
                f"{len(v)} ids from {v[0]!r}" if isinstance(v, list) and len(v) > 3 and v else repr(v)
            )  # noqa: E731
            raise IdentityError(f"{where}: its {field} is {shown(got)}, but {shown(want)} {source}")


def hash_of_identities(identities: list[Mapping[str, Any] | None]) -> str:
    """One hash over the identity records of the files a job read, in order (its inputs' provenance)."""
    return config_sha([dict(i) if i is not None else None for i in identities])
