"""Compiled MuJoCo models kept on disk, so that a simulator job does not compile its scene again.

A process's first compile of a LIBERO scene is mostly decoding the scene's PNG textures (two of them 4096 x
4096) and parsing its meshes; loading the compiled binary (``mj_saveModel``'s format) skips both, and the
loaded model is the compiled one byte for byte (what each costs: ``benchmarks/model_cache.py``). Every
LIBERO-Goal task compiles the same XML (one scene, goals apart), so one file serves the suite's 50-odd
simulator jobs of a default run. A model is keyed by the XML, MuJoCo's version and the size and mtime of
every file the XML names; an XML that names a file by a relative path (which the key cannot resolve) is
compiled, never cached.

Where: ``$VLAPROBE_MODEL_CACHE`` (``off`` disables it), else ``$XDG_CACHE_HOME/vlaprobe/mujoco`` (by default
``~/.cache/vlaprobe/mujoco``). About 220 MB a LIBERO scene; the least recently used beyond ``MAX_MODELS`` are
removed. A damaged file is compiled again and replaced; writes are atomic, so jobs side by side share it.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger(__name__)

CACHE_ENV = "VLAPROBE_MODEL_CACHE"
MAX_MODELS = 8
_FILE_ATTR = re.compile(r'\bfile="([^"]*)"')


def cache_dir() -> Path | None:
    """The directory of the model cache (``CACHE_ENV``, else the XDG cache); None where it is turned off."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return (
            None if value.strip().lower() in ("", "0", "off", "none", "false") else Path(value).expanduser()
        )
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = Path.home() / ".cache"
        except (RuntimeError, KeyError):  # no home directory to resolve (some batch environments): no cache
            return None
    return Path(base) / "vlaprobe" / "mujoco"


def model_key(xml: str) -> str | None:
    """The cache key of ``xml``'s compiled model, or None where it names a file the key cannot follow (a
    relative or missing path)."""
    import mujoco

    h = hashlib.sha256()
    h.update(f"mujoco {mujoco.__version__}\n".encode())
    h.update(xml.encode())
    for name in sorted(set(_FILE_ATTR.findall(xml))):
        path = Path(name)
        if not path.is_absolute():
            return None
        try:
            st = path.stat()
        except OSError:
            return None
        h.update(f"\n{name}\0{st.st_size}\0{st.st_mtime_ns}".encode())
    return h.hexdigest()


def load_or_compile(xml: str, directory: Path | None = None):
    """``mujoco.MjModel.from_xml_string(xml)``, from the cache in ``directory`` (``cache_dir()`` where None)
    where it holds the model, else compiled and stored there."""
    import mujoco

    directory = cache_dir() if directory is None else directory
    key = model_key(xml) if directory is not None else None
    if key is None:
        return mujoco.MjModel.from_xml_string(xml)
    path = Path(directory) / f"{key}.mjb"
    if path.exists():
        t0 = time.perf_counter()
        try:
            model = mujoco.MjModel.from_binary_path(str(path))
        except Exception as exc:  # a damaged file: compile again and replace it
            log.warning("model cache: %s unreadable (%s); compiling again", path, exc)
        else:
            os.utime(path)  # least recently used goes first
            log.info("model cache: loaded %s in %.2f s", path.name, time.perf_counter() - t0)
            return model
    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_string(xml)
    compile_s = time.perf_counter() - t0
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        mujoco.mj_saveModel(model, str(tmp), None)
        os.replace(tmp, path)
        _prune(path.parent)
        log.info("model cache: compiled in %.2f s, stored as %s", compile_s, path)
    except OSError as exc:  # a full or read-only disk costs the next job a compile, nothing else
        log.warning("model cache: could not store %s (%s)", path, exc)
        tmp.unlink(missing_ok=True)
    return model


def _prune(directory: Path, keep: int = MAX_MODELS) -> None:
    """Remove the least recently used models beyond ``keep``."""
    files = sorted(directory.glob("*.mjb"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in files[keep:]:
        old.unlink(missing_ok=True)


@contextmanager
def cached_models(directory: Path | None = None) -> Iterator[None]:
    """Every robosuite simulator built inside the block gets its model through ``load_or_compile`` (patches
    ``MjSim.from_xml_string`` for the block only: single-threaded construction)."""
    from robosuite.utils.binding_utils import MjSim

    original = MjSim.__dict__["from_xml_string"]

    def from_xml_string(cls, xml):
        return cls(load_or_compile(xml, directory))

    MjSim.from_xml_string = classmethod(from_xml_string)
    try:
        yield
    finally:
        MjSim.from_xml_string = original
