"""Content hashes of the artefacts the project writes, checked by every loader.

Every file the project writes and reads back carries a SHA-256 of its content in its own metadata, and its loader
recomputes it before using anything in the file. A corrupted file (a flipped bit, a truncation, a foreign file
under the expected name) therefore raises one :class:`CorruptArtefactError` naming the file, never a raw library
error and never a silently different result. The hash covers what determines the behaviour and the metadata the
loader checks; it leaves out only the hash field itself.

What is hashed, per artefact, and where the hash is stored:

* checkpoint ``.pt`` (:mod:`training.policy`): the JSON of the format, sizes, config, margin and metadata, then
  each tensor of the state dict in key order (name, dtype, shape, bytes); in the payload's ``sha256`` entry;
* numpy export ``.npz`` (:mod:`training.deploy.numpy`): each array in name order (name, dtype, shape, bytes),
  then the JSON header; in the header's ``sha256``;
* TorchScript ``.ts`` (:mod:`training.deploy.torchscript`), a zip archive: each member in name order (name,
  bytes) except ``extra/meta.json`` and ``.data/serialization_id`` (a random id torch writes on every save),
  then the metadata; in ``meta.json``'s ``sha256``;
* ONNX ``.onnx`` (:mod:`training.deploy.onnx`): the model serialized without its ``metadata_props``, then the
  metadata; in ``meta.json``'s ``sha256``;
* stored results ``.pkl`` (:class:`~experts.experiment.runner.ResultStore`: reproduction runs, dataset shards,
  DAgger and evaluation stores): the pickle bytes, in an envelope of a magic line with the hash (:func:`seal`).

JSON is hashed in one canonical form (sorted keys, no spaces), so the hash does not depend on how a file was
pretty-printed. Writers also write atomically (:func:`atomic_write`): a killed process leaves the previous file or
the new one, never half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

MISMATCH = "content hash mismatch (the file is corrupted or was modified)"
"""The reason of a :class:`CorruptArtefactError` whose content does not match its stored hash."""

MAGIC = b"hrc-sealed-v1 sha256="
"""First bytes of a sealed file (:func:`seal`): the magic, then 64 hex digits and a newline, then the payload."""

HASH_KEY = "sha256"
"""The metadata entry that holds an artefact's content hash."""


class CorruptArtefactError(ValueError):
    """A file the project wrote is corrupted, truncated or not what its name says.

    Args:
        path: The file.
        reason: What is wrong with it (the message is ``"<path>: <reason>"``).
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # Rebuilt from (path, reason), so the error survives the trip from a worker process to the driver.
        return type(self), (self.path, self.reason)


DETAIL = 100
"""Characters of a library's own error message kept in an :func:`unreadable` error (its first line)."""


def unreadable(path: str | Path, kind: str, error: BaseException | str) -> CorruptArtefactError:
    """The error for a file that its library cannot parse as ``kind`` (truncated, corrupted or foreign).

    A zip member whose CRC-32 fails is a content mismatch found by the archive's own checksum before the content
    hash, and is reported as one (:data:`MISMATCH`). Otherwise the library's message is cut to its first line and
    :data:`DETAIL` characters, so the error stays one line.
    """
    if isinstance(error, zipfile.BadZipFile) and "CRC" in str(error):
        return CorruptArtefactError(path, MISMATCH)
    text = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
    lines = text.strip().splitlines() or [""]
    detail = lines[0] if len(lines[0]) <= DETAIL else lines[0][: DETAIL - 1] + "…"
    return CorruptArtefactError(path, f"not a readable {kind} (truncated, corrupted or another kind of file; {detail})")


def canonical_json(value: Any) -> bytes:
    """``value`` as JSON in one canonical form: sorted keys, no spaces, ASCII."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str).encode()


class Digest:
    """An incremental SHA-256 over named, length-prefixed parts (part boundaries cannot shift)."""

    def __init__(self) -> None:
        self._hash = hashlib.sha256()

    def blob(self, name: str, data: bytes) -> Digest:
        """Add ``data`` under ``name``."""
        for part in (name.encode(), bytes(data)):
            self._hash.update(len(part).to_bytes(8, "little"))
            self._hash.update(part)
        return self

    def json(self, name: str, value: Any) -> Digest:
        """Add the canonical JSON of ``value`` under ``name``."""
        return self.blob(name, canonical_json(value))

    def array(self, name: str, array: np.ndarray) -> Digest:
        """Add an array: its dtype, shape and bytes (C order)."""
        array = np.asarray(array)
        self.json(f"{name}:layout", [array.dtype.str, list(array.shape)])
        return self.blob(name, array.tobytes(order="C"))

    def hexdigest(self) -> str:
        """The hash as 64 hex digits."""
        return self._hash.hexdigest()


def without_hash(meta: dict[str, Any]) -> dict[str, Any]:
    """``meta`` less its :data:`HASH_KEY` entry (what the hash of the metadata covers)."""
    return {key: value for key, value in meta.items() if key != HASH_KEY}


def verify(path: str | Path, stored: Any, actual: str) -> None:
    """Raise :class:`CorruptArtefactError` unless ``stored`` (the hash found in the file) is ``actual``."""
    if stored != actual:
        raise CorruptArtefactError(path, MISMATCH)


def no_hash(path: str | Path, rewrite: str) -> CorruptArtefactError:
    """The error for a file of an older format that carries no content hash; ``rewrite`` says how to renew it."""
    return CorruptArtefactError(path, f"no content hash (written by an older hrc-game); {rewrite}")


def seal(payload: bytes) -> bytes:
    """``payload`` in an envelope that carries its SHA-256 (see :func:`unseal`)."""
    return MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


def is_sealed(data: bytes) -> bool:
    """Whether ``data`` starts like an envelope of :func:`seal`."""
    return data.startswith(MAGIC)


def unseal(path: str | Path, data: bytes) -> bytes:
    """The payload of an envelope of :func:`seal`, after checking its hash.

    Raises:
        CorruptArtefactError: not an envelope, or the payload does not match its hash.
    """
    if not is_sealed(data):
        raise unreadable(path, "sealed file", "no envelope")
    start = len(MAGIC)
    stored, newline, payload = data[start : start + 64], data[start + 64 : start + 65], data[start + 65 :]
    if newline != b"\n":
        raise unreadable(path, "sealed file", "malformed envelope")
    if stored.decode("ascii", "replace") != hashlib.sha256(payload).hexdigest():
        raise CorruptArtefactError(path, MISMATCH)
    return payload


def read_bytes(path: str | Path, what: str) -> bytes:
    """The bytes of ``path``, read once (then parsed from memory, so what is checked is what is used).

    Raises:
        FileNotFoundError: no such file (the message starts with ``what``).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} at {path}")
    return path.read_bytes()


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def atomic_write(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably: a temporary file beside it, fsync, then a rename.

    A process killed at any moment leaves either the previous file or the complete new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def remove_stale_temporaries(directory: str | Path) -> list[Path]:
    """Delete the temporary files of :func:`atomic_write` in ``directory`` left by processes that died.

    Returns:
        The files removed.
    """
    removed = []
    for path in Path(directory).glob(".*.tmp*"):
        pid = path.name.rpartition(".tmp")[2]
        if path.is_file() and pid.isdigit() and not pid_alive(int(pid)):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
