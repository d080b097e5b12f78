"""Self-describing checkpoints: ``<dir>/manifest.json`` plus safetensors weights. Never unpickles.

Saving is atomic: the weights go to a new content-named file first and the manifest naming it
replaces the old manifest last, so a crash at any point leaves a complete checkpoint (the old
one or the new one). Weight files no manifest names are removed after a successful save.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from safetensors import SafetensorError, safe_open

import ragstereo
from ragstereo.core.files import checked_target, file_mode

if TYPE_CHECKING:
    import torch

FORMAT_VERSION = 1
MANIFEST = "manifest.json"


class CheckpointError(ValueError):
    """A checkpoint folder is missing, incomplete or of an unknown format."""


def save_file(tensors: dict, path, metadata: dict | None = None) -> None:
    """safetensors' writer for PyTorch tensors, imported when first used: reading a manifest (as
    ``predict`` on onnxruntime does) needs no PyTorch."""
    from safetensors.torch import save_file as write

    write(tensors, path, metadata=metadata)


def load_file(path) -> dict:
    """safetensors' reader for PyTorch tensors, imported when first used (see :func:`save_file`)."""
    from safetensors.torch import load_file as read

    return read(path)


def model_digest(manifest: dict[str, Any]) -> str:
    """A digest of the manifest's ``model`` section, kept in the weights file's metadata: a manifest
    edited after saving (a changed ``maxdisp`` loads into the same tensor shapes) is then refused."""
    return hashlib.sha256(json.dumps(manifest.get("model"), sort_keys=True).encode()).hexdigest()


def save_checkpoint(directory: str | os.PathLike, tensors: dict[str, torch.Tensor], manifest: dict[str, Any]) -> Path:
    """Write ``tensors`` and ``manifest`` (plain JSON data) to ``directory`` atomically. Neither
    ``directory`` nor its manifest may be a symbolic link (see ``files.checked_target``)."""
    directory = Path(directory)
    checked_target(directory / MANIFEST, directory.parent)
    directory.mkdir(parents=True, exist_ok=True)
    flat = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    fd, tmp = tempfile.mkstemp(prefix=".weights.", suffix=".safetensors", dir=directory)
    os.close(fd)
    try:
        try:
            save_file(flat, tmp, metadata={"model_digest": model_digest(manifest)})
        except SafetensorError as exc:  # a full disk, a quota: say so as any other write would
            raise OSError(f"{directory}: the weights could not be written ({exc})") from None
        os.chmod(tmp, file_mode())  # mkstemp's (and safetensors') 0600 -> what the umask gives a new file
        digest = hashlib.sha256(Path(tmp).read_bytes()).hexdigest()[:16]
        weights = f"weights-{digest}.safetensors"
        os.replace(tmp, directory / weights)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    full = {"format_version": FORMAT_VERSION, "package_version": ragstereo.__version__, **manifest, "weights": weights}
    fd, tmp_manifest = tempfile.mkstemp(prefix=".manifest.", suffix=".json", dir=directory)
    os.fchmod(fd, file_mode())
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(full, fh, indent=2)
        os.replace(tmp_manifest, directory / MANIFEST)
    finally:
        if os.path.exists(tmp_manifest):
            os.unlink(tmp_manifest)
    for stale in directory.glob("weights-*.safetensors"):
        if stale.name != weights:
            stale.unlink()
    return directory


def read_manifest(directory: str | os.PathLike) -> dict[str, Any]:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise CheckpointError(f"{directory}: not a ragstereo model folder (no {MANIFEST})")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: corrupt manifest ({exc})") from exc
    if not isinstance(manifest, dict):
        raise CheckpointError(f"{path}: corrupt manifest (a JSON object expected, got {type(manifest).__name__})")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {manifest.get('format_version')!r}, "
                              f"this ragstereo reads {FORMAT_VERSION}")
    return manifest


def _weights_path(directory: Path, name) -> Path:
    """The weights file a manifest names: a plain file name inside the model folder, nothing else
    (no path separators, no ``..``, no symlink leading out of the folder)."""
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name:
        raise CheckpointError(f"{directory}: the manifest's weights entry {name!r} is not a file name in the folder")
    path = directory / name
    if path.is_symlink() and path.resolve().parent != directory.resolve():
        raise CheckpointError(f"{directory}: the weights file {name!r} links outside the model folder")
    return path


def load_checkpoint(directory: str | os.PathLike) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The manifest and the tensors (on CPU) of a checkpoint folder."""
    manifest = read_manifest(directory)
    weights = _weights_path(Path(directory), manifest.get("weights"))
    if not weights.is_file():
        raise CheckpointError(f"{directory}: manifest names {manifest.get('weights')!r}, which is missing")
    try:
        tensors = load_file(weights)
        with safe_open(weights, "pt") as fh:
            saved = (fh.metadata() or {}).get("model_digest")
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointError(f"{weights}: unreadable weights ({exc})") from exc
    if saved is not None and saved != model_digest(manifest):  # weights saved before digests have none
        raise CheckpointError(f"{directory}: the manifest's model section is not the one its weights were saved "
                              "with (edited after saving?)")
    return manifest, tensors


def model_folder(path: str | os.PathLike) -> Path:
    """The checkpoint folder of ``path``: a run (or learn) folder's ``model/``, else ``path`` itself."""
    path = Path(path)
    return path / "model" if (path / "model" / "manifest.json").is_file() else path
