"""``write_atomic``: the whole file or none, text as UTF-8, and a refusal named by the file meant."""

from __future__ import annotations

from pathlib import Path

import pytest

from bimloc.core.errors import BimlocError
from bimloc.core.files import check_writable, write_atomic


def test_writes_the_whole_file_and_leaves_no_partial(tmp_path: Path) -> None:
    out = write_atomic(tmp_path / "new" / "plan.geojson", "Geschoß 1 — Süd")
    assert out.read_bytes() == "Geschoß 1 — Süd".encode()
    assert [p.name for p in out.parent.iterdir()] == ["plan.geojson"]


def test_a_path_that_cannot_be_written_names_the_file(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("")
    target = tmp_path / "a-file" / "x.ttl"
    with pytest.raises(BimlocError, match="is not a folder") as err:
        write_atomic(target, b"data")
    assert str(err.value).startswith(f"{target}: ")
    with pytest.raises(BimlocError, match="a-file is not a folder"):  # under a folder it would make
        write_atomic(tmp_path / "a-file" / "sub" / "x.ttl", b"data")


def test_an_output_that_could_not_be_written_is_refused_before_the_run(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("")
    check_writable(None, tmp_path / "new" / "deeper" / "est.tum")  # folders still to be made: fine
    with pytest.raises(BimlocError, match="a-file is not a folder"):
        check_writable(tmp_path / "est.tum", tmp_path / "a-file" / "run.png")


def test_writers_racing_for_one_path_leave_one_whole_file(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    target = tmp_path / "digest.txt"
    texts = [str(i) * 200_000 for i in range(8)]
    with ThreadPoolExecutor(8) as pool:
        list(pool.map(lambda t: write_atomic(target, t), texts))  # a shared partial file: BimlocError
    assert target.read_text() in texts
    assert [p.name for p in tmp_path.iterdir()] == ["digest.txt"]
