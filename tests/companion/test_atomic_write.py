"""companion.atomic_write: the content lands whole, an error leaves no tmp file and the old file intact."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.atomic_write import atomic_open, write_atomic


def test_bytes_and_text_land_whole(tmp_path: Path) -> None:
    write_atomic(tmp_path / "a.bin", b"\x00\x01payload")
    write_atomic(tmp_path / "b.txt", "héllo\n")
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01payload"
    assert (tmp_path / "b.txt").read_bytes() == "héllo\n".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "b.txt"]  # no tmp file left


def test_replaces_an_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "report.json"
    target.write_text("old and longer than the new one")
    write_atomic(target, "new")
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_an_error_while_writing_leaves_the_old_file_and_no_tmp(tmp_path: Path) -> None:
    target = tmp_path / "checkpoint.npz"
    target.write_bytes(b"previous")
    with pytest.raises(RuntimeError, match="disk on fire"), atomic_open(target, "wb") as fh:
        fh.write(b"half a checkp")
        raise RuntimeError("disk on fire")
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]


def test_an_error_before_any_file_existed_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(TypeError):
        write_atomic(tmp_path / "x.txt", 42)  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_the_file_object_is_usable_by_writers_that_take_one(tmp_path: Path) -> None:
    import json

    with atomic_open(tmp_path / "d.json", "w", encoding="utf-8") as fh:
        json.dump({"k": [1, 2]}, fh)
    assert json.loads((tmp_path / "d.json").read_text()) == {"k": [1, 2]}
    with pytest.raises(ValueError, match="mode"), atomic_open(tmp_path / "e", "a"):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json"]
