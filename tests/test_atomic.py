"""Atomic writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from sysid.atomic import atomic_dir, atomic_path, atomic_write_text


def test_atomic_write_text_creates_the_folder_and_leaves_no_temporary_file(tmp_path: Path):
    target = tmp_path / "a" / "b.json"
    atomic_write_text(target, "{}\n")
    assert target.read_text() == "{}\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["b.json"]


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary_one(tmp_path: Path):
    target = tmp_path / "keep.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_atomic_write_sets_the_mode_asked_for(tmp_path: Path):
    target = atomic_write_text(tmp_path / "report.html", "<html></html>", mode=0o644)
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o644


def test_atomic_dir_replaces_a_folder_whole(tmp_path: Path):
    out = tmp_path / "bag"
    out.mkdir()
    (out / "old.db3").write_text("old")
    with atomic_dir(out) as staging:
        (staging / "new.db3").write_text("new")
        built = staging
    assert not built.exists() or built == out
    assert sorted(p.name for p in out.iterdir()) == ["new.db3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_atomic_dir_leaves_the_old_folder_when_the_writer_fails(tmp_path: Path):
    out = tmp_path / "bag"
    out.mkdir()
    (out / "old.db3").write_text("old")
    with pytest.raises(ValueError), atomic_dir(out) as staging:
        (staging / "new.db3").write_text("new")
        raise ValueError("bad message")
    assert sorted(p.name for p in out.iterdir()) == ["old.db3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
