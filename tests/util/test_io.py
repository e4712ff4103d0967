"""The one atomic writer (util/io.py): whole file or the old file, never a partial one, no leftovers."""

import csv
import json

import pytest

from mpcbench.errors import UserError
from mpcbench.util.io import atomic_path, check_writable, write_csv, write_json, write_text


def test_writers_replace_whole_files(tmp_path):
    write_json(tmp_path / "a" / "r.json", {"x": float("nan"), "y": [1, 2]})
    assert json.loads((tmp_path / "a" / "r.json").read_text()) == {"x": None, "y": [1, 2]}
    write_text(tmp_path / "t.md", "one\n")
    write_text(tmp_path / "t.md", "two\n")
    assert (tmp_path / "t.md").read_text() == "two\n"
    write_csv(tmp_path / "s.csv", ["k", "v"], ([k, k * k] for k in range(3)))
    assert list(csv.reader(open(tmp_path / "s.csv"))) == [["k", "v"], ["0", "0"], ["1", "1"], ["2", "4"]]
    assert sorted(p.name for p in tmp_path.rglob("*.part*")) == []


def test_failed_write_keeps_the_old_file_and_leaves_nothing(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("old\n")

    def rows():
        yield [1, 2]
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        write_csv(f, ["a", "b"], rows())
    assert f.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["r.csv"]
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "fig.png") as tmp:
        assert tmp.suffix == ".png"  # writers that pick the format by extension still work
        tmp.write_bytes(b"half")
        raise RuntimeError("savefig failed")
    assert not (tmp_path / "fig.png").exists() and [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_check_writable_writes_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    check_writable(tmp_path / "new" / "deep" / "r.json", "--json")
    check_writable(tmp_path / "newdir", "--out", directory=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    with pytest.raises(UserError, match="expected a directory, got the existing file"):
        check_writable(tmp_path / "file", "--out", directory=True)
    with pytest.raises(UserError, match="under the file"):
        check_writable(tmp_path / "file" / "r.json", "--json")
    with pytest.raises(UserError, match="expected a writable location"):
        check_writable("/proc/r.json", "--json")
