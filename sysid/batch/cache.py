"""Step hashes and the cache of step results (``<output>/.sysid-cache.json``).

Each step's hash is the SHA-256 of its input logs or upstream hashes, the relevant settings and
the sysid version. A re-run skips a step whose hash is unchanged and whose outputs still exist.
The cache is keyed by `StepId.key`, the same strings as before the package existed, so caches
written by earlier versions of this code stay valid.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sysid import __version__
from sysid.atomic import atomic_write_text
from sysid.batch.steps import StepId

CACHE_FILE = ".sysid-cache.json"


def digest(obj: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of `obj` (sorted keys; non-JSON values as str)."""
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def file_sha(path: Path | str | None) -> str | None:
    """SHA-256 of a file's bytes, or None for no path or a missing file."""
    from sysid.dataset import sha256_path

    if path is None:
        return None
    p = Path(path)
    return sha256_path(p) if p.exists() else None


def json_default(obj: Any) -> Any:
    """JSON for numpy scalars and arrays (their values) and anything else (its str)."""
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    return str(obj)


def jsonable(obj: Any) -> Any:
    """`obj` as plain JSON data (what a task may return across processes)."""
    return json.loads(json.dumps(obj, default=json_default))


def write_json(obj: Any, path: Path) -> None:
    """Write `obj` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(obj, indent=1, default=json_default))


class Cache:
    """The step results of the last run: step key -> ``{hash, status, result}``.

    A file of another sysid version, or one that cannot be read, is an empty cache.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            data = json.loads(path.read_text())
            ok = isinstance(data, dict) and data.get("sysid_version") == __version__
            self.steps: dict[str, Any] = data.get("steps", {}) if ok else {}
        except (OSError, ValueError):
            self.steps = {}

    def previous(self, step: StepId) -> dict[str, Any]:
        """The last stored result of `step`, whatever its hash ({} if none)."""
        return (self.steps.get(step.key) or {}).get("result") or {}

    def hit(self, step: StepId, digest: str, outputs: Iterable[Path] = ()) -> dict[str, Any] | None:
        """The stored result if `step` succeeded with hash `digest` and `outputs` exist."""
        entry = self.steps.get(step.key)
        if not entry or entry.get("hash") != digest or entry.get("status") != "ok":
            return None
        if not all(Path(p).exists() for p in outputs):
            return None
        return entry.get("result")

    def store(self, step: StepId, digest: str, result: Any, ok: bool = True) -> None:
        self.steps[step.key] = {
            "hash": digest,
            "status": "ok" if ok else "failed",
            "result": result,
        }

    def save(self, keep: Iterable[StepId]) -> None:
        """Write the entries of the steps in `keep` (steps no longer planned are dropped)."""
        keys = {step.key for step in keep}
        data = {
            "sysid_version": __version__,
            "steps": {k: v for k, v in self.steps.items() if k in keys},
        }
        atomic_write_text(
            self.path, json.dumps(data, indent=1, sort_keys=True, default=json_default)
        )
