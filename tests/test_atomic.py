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


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_files_and_folders_get_the_permissions_of_the_users_umask(tmp_path: Path):
    target = atomic_write_text(tmp_path / "metrics.json", "{}")
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o666 & ~_umask()  # 0o644 under 022
    with atomic_dir(tmp_path / "data") as staging:
        (staging / "part-0.parquet").write_text("x")
    assert stat.S_IMODE(os.stat(tmp_path / "data").st_mode) == 0o777 & ~_umask()


def test_simulated_logs_are_readable_by_others_under_umask_022(tmp_path: Path):
    from sysid.cli import main

    if _umask() != 0o022:
        pytest.skip("the check is for umask 022")
    for name, fmt in (("f.csv", "csv"), ("f.ulg", "ulog")):
        out = str(tmp_path / name)
        assert main(["simulate", "-o", out, "--format", fmt, "--duration", "12"]) == 0
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o644
        sidecar = tmp_path / f"{name}.sim.json"
        assert stat.S_IMODE(os.stat(sidecar).st_mode) == 0o644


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
