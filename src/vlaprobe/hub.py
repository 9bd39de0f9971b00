"""Model files on this machine only: local directories or the local Hugging Face cache, never a download.

One place for what every model loader shares: the error that names a missing model and how to supply it,
telling a local path from a hub id, resolving a cached id to its snapshot, and strict loading that refuses a
partly random model. A bottom-level module: it imports nothing of vlaprobe.
"""

from __future__ import annotations

from pathlib import Path


class ModelNotFoundError(FileNotFoundError):
    """A configured model id or directory that is not on this machine."""


def is_local(model: str) -> bool:
    """Whether ``model`` names a path (absolute, relative with ``.``, or existing) rather than a hub id."""
    path = Path(model).expanduser()
    return path.is_absolute() or model.startswith(".") or path.exists()


def download_hint(model: str) -> str:
    return (
        f"on a machine with hub access run `hf download {model} --local-dir /path/to/{Path(model).name}` and "
        f"set `model:` to that directory"
    )


def local_checkpoint(
    model: str, who: str, revision: str | None = None, extra_hint: str = "", what: str = "checkpoint"
) -> str:
    """The checkpoint directory of ``model``: the directory itself, or a cached hub id's snapshot at
    ``revision``; it must hold a ``config.json``. Everything downstream reads that directory, so no loader can
    reach the hub or mix revisions."""
    path = Path(model).expanduser()
    if not is_local(model):
        from huggingface_hub import snapshot_download
        from huggingface_hub.errors import LocalEntryNotFoundError

        try:
            path = Path(snapshot_download(model, revision=revision, local_files_only=True))
        except (LocalEntryNotFoundError, FileNotFoundError, ValueError) as exc:
            raise ModelNotFoundError(
                f"{who}: model {model!r} is not in the local Hugging Face cache and vlaprobe "
                f"never downloads. {download_hint(model).capitalize()}{extra_hint}."
            ) from exc
    if not (path / "config.json").is_file():
        raise ModelNotFoundError(
            f"{who}: no {what} at {str(path)!r} (config.json missing); vlaprobe never "
            f"downloads: {download_hint('<id>')}"
        )
    return str(path)


def load_pretrained(cls_name, model: str, who: str, revision: str | None = None, **kwargs):
    """``cls.from_pretrained`` from a local directory or the local HF cache only; refuses partial weights.

    ``cls_name`` is a transformers class name or a class (e.g. one from a checkpoint's own code). A missing
    model raises :class:`ModelNotFoundError` naming the id and how to supply a local copy.
    """
    import transformers

    transformers.utils.logging.disable_progress_bar()
    cls = getattr(transformers, cls_name) if isinstance(cls_name, str) else cls_name
    cls_name = cls.__name__
    path = Path(model).expanduser()
    looks_local = is_local(model)
    if looks_local and not path.is_dir():
        raise ModelNotFoundError(f"{who}: model directory {str(path)!r} does not exist")
    try:
        net, info = cls.from_pretrained(
            str(path) if looks_local else model,
            local_files_only=True,
            revision=revision,
            output_loading_info=True,
            **kwargs,
        )
    except OSError as exc:
        raise ModelNotFoundError(
            f"{who}: model {model!r} is not on this machine and vlaprobe never downloads. Put a copy on disk "
            f"(on a machine with hub access: `hf download {model} --local-dir /path/to/{Path(model).name}`, or "
            f"`{cls_name}.from_pretrained(...).save_pretrained(dir)`) and set the backbone's `model:` to that local "
            f"directory, or fill the Hugging Face cache (HF_HOME) with it."
        ) from exc
    except RuntimeError as exc:  # e.g. tensor shapes of another architecture
        raise ModelNotFoundError(
            f"{who}: checkpoint {model!r} does not fit {cls_name}: refusing a partly "
            f"random model ({str(exc).splitlines()[0]})"
        ) from exc
    missing = sorted(info.get("missing_keys") or [])
    if missing:
        raise ModelNotFoundError(
            f"{who}: checkpoint {model!r} lacks {len(missing)} weight(s) of "
            f"{cls_name} (e.g. {missing[:3]}); refusing a partly random model"
        )
    return net
