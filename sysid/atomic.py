"""Atomic file output: write beside the target under a temporary name, then rename.

A reader never sees half a file, and a failure leaves the old file (or nothing) in place. Every
writer in sysid goes through here (ARCHITECTURE.md, "Files and writes").
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "DEFAULT_DIR_MODE",
    "DEFAULT_FILE_MODE",
    "atomic_dir",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "replace_tree",
    "staging_dir",
]


def _umask() -> int:
    # The only way to read the umask is to set it; done once, at import, before any thread.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# What open() and mkdir() would give under the user's umask: mkstemp and mkdtemp make their
# files and folders private (0o600, 0o700), which a renamed output must not keep.
DEFAULT_FILE_MODE = 0o666 & ~_umask()
DEFAULT_DIR_MODE = 0o777 & ~_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, mode: int | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    Parameters
    ----------
    path
        The file to produce. Its folder is created.
    mode
        Permission bits for the result; default what the user's umask gives a new file
        (`DEFAULT_FILE_MODE`, 0o644 under umask 022).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("done")
    >>> target.read_text()
    'done'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, DEFAULT_FILE_MODE if mode is None else mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, mode: int | None = None
) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``.

    Parameters
    ----------
    path
        The file to write.
    data
        Its whole content.
    mode
        Permission bits, as in `atomic_path`.
    """
    with atomic_path(path, mode=mode) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, mode: int | None = None) -> Path:
    """Write ``text`` as UTF-8 to ``path`` atomically; returns ``path``.

    Parameters
    ----------
    path
        The file to write.
    text
        Its whole content.
    mode
        Permission bits, as in `atomic_path`.
    """
    return atomic_write_bytes(path, text.encode("utf-8"), mode=mode)


@contextlib.contextmanager
def staging_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield an empty folder beside ``path`` to build outputs in; it is removed on exit.

    The caller moves what it built onto its targets (`replace_tree`, or one rename per file);
    whatever is left, on success or failure, goes with the folder.

    Parameters
    ----------
    path
        The output the staged files are for; the folder is made in its parent.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = _made_dir(path)
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield an empty staging folder beside ``path``; on success it replaces ``path``.

    An existing folder at ``path`` is swapped out whole and then removed, so ``path`` holds
    either the old tree or the new one. The staging folder is removed on failure.

    Parameters
    ----------
    path
        The folder (or single file) to produce.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = _made_dir(path)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    replace_tree(staging, path)


def _made_dir(path: Path) -> Path:
    """A new empty folder beside ``path``, with the permissions the user's umask gives."""
    staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(staging, DEFAULT_DIR_MODE)
    return staging


def replace_tree(built: Path, path: Path) -> None:
    """Move ``built`` onto ``path``, swapping out an existing folder there as one rename.

    Parameters
    ----------
    built
        A finished file or folder, on the same file system as ``path``.
    path
        Where it goes; an existing folder there is moved aside, then removed.
    """
    if path.is_dir() and not path.is_symlink():
        old = path.with_name(f".{path.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(path, old)
        os.replace(built, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(built, path)
