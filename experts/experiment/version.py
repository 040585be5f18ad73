"""Provenance of stored results: the code version and, for timings, the machine.

The code version is the package version, the git commit and a hash of the sources.
One definition for every artefact the project writes (reproduction manifests, datasets, checkpoints,
evaluation stores), so a result can always be traced to the code that produced it. The git queries are
read-only and fail soft: outside a checkout the commit is ``"unknown"``. Timings also depend on the CPU (the same
code runs two to three times slower on some of the project's 2-core machines than on others), so every
benchmark page names it (:func:`machine_label`).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from collections.abc import Iterable
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
"""The directory holding the project's packages (the checkout, or site-packages when installed)."""

PACKAGES = ("hrc_env", "experts", "training")
"""The project's top-level packages."""


def source_files(parts: Iterable[str]) -> list[Path]:
    """The ``.py`` files of ``parts``, sorted within each part.

    Each part is a package folder (searched recursively) or a single file, relative to :data:`ROOT`.
    """
    files: list[Path] = []
    for part in parts:
        path = ROOT / part
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    return files


def source_digest(parts: Iterable[str] = PACKAGES) -> str:
    """SHA-256 of the sources of ``parts`` (see :func:`source_files`), paths included."""
    digest = hashlib.sha256()
    for path in source_files(parts):
        digest.update(str(path.relative_to(ROOT)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _git(*args: str) -> str:
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@lru_cache(maxsize=1)
def code_version() -> dict[str, Any]:
    """The package version, the git commit, the files that differ from it, and the source digest.

    Cached per process: a long run reports the code it started with.
    """
    try:
        version = metadata.version("hrc-game")
    except metadata.PackageNotFoundError:
        version = "unknown"
    dirty = _git("status", "--porcelain", "--", *PACKAGES)
    return {
        "package": version,
        "commit": _git("rev-parse", "HEAD"),
        "dirty_files": [] if dirty == "unknown" else dirty.splitlines(),
        "source_sha256": source_digest(),
    }


def code_label() -> str:
    """A one-line form of :func:`code_version`, ``hrc-game 0.1.0 (git 1a2b3c4)``, for metadata fields."""
    info = code_version()
    commit = info["commit"][:7] if info["commit"] != "unknown" else "unknown"
    dirty = "+dirty" if info["dirty_files"] else ""
    return f"hrc-game {info['package']} (git {commit}{dirty})"


def cpu_model(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The CPU's model name (Linux's ``/proc/cpuinfo``), else what :mod:`platform` knows, else ``"unknown CPU"``."""
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_label() -> str:
    """``"AMD EPYC, 2 logical CPUs, x86_64"``: the CPU model, the logical CPU count and the architecture."""
    return f"{cpu_model()}, {os.cpu_count()} logical CPUs, {platform.machine()}"
