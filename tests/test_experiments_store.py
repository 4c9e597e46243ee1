"""The results store: checked reads, orphaned temporary files, durable writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from cnaplib import io as cnap_io
from cnaplib.experiments import InvalidResultWarning, load_results, reproduce
from cnaplib.io import atomic_write_json, clean_orphans, read_json
from toy_experiment import files, toy  # noqa: F401 (pytest fixture)


def _dead_pid() -> int:
    """The PID of a process that has exited (and been reaped)."""
    out = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(out.stdout)


@pytest.mark.parametrize(
    "content, reason",
    [
        (b"[1]", "a JSON list, not an object"),
        (b"\xff\xfe not utf-8", "UnicodeDecodeError"),
        (b"{ not json", "JSONDecodeError"),
        (b'{"per_item": [1]}', "no 'spec' object"),
    ],
)
def test_an_invalid_file_is_named_treated_as_missing_and_redone(tmp_path, toy, content, reason):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    path = tmp_path / "quick" / "toy" / "x1.json"
    path.write_bytes(content)
    with pytest.warns(InvalidResultWarning, match=reason) as caught:
        assert set(load_results("toy", "quick", tmp_path)) == {"x0", "x2"}
    assert str(path) in str(caught[0].message)
    t = toy()
    with pytest.warns(InvalidResultWarning):
        summary = reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == ["x1"] and summary.skipped == ["x0", "x2"]
    assert read_json(path)["per_item"] == [1]


def test_a_file_missing_a_key_the_report_reads_does_not_count_as_done(tmp_path, toy):
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    path = tmp_path / "quick" / "toy" / "x2.json"
    result = read_json(path)
    del result["per_item"]
    path.write_text(json.dumps(result))
    with pytest.warns(InvalidResultWarning, match=r"missing keys \['per_item'\]"):
        assert "x2" not in load_results("toy", "quick", tmp_path)
    t = toy()
    with pytest.warns(InvalidResultWarning):
        reproduce("toy", "quick", tmp_path, progress=False)
    assert t.calls == ["x2"]


def test_dotted_result_keys_look_inside(tmp_path, toy):
    toy(result_keys=("per_item", "train.curve"))  # the toy's results have no 'train'
    reproduce("toy", "quick", tmp_path, progress=False)
    with pytest.warns(InvalidResultWarning, match=r"train\.curve"):
        assert load_results("toy", "quick", tmp_path) == {}


def test_orphaned_temporary_files_of_dead_writers_are_removed(tmp_path):
    dead, live = _dead_pid(), os.getppid()  # our parent is alive and not us
    orphan = tmp_path / f".x0.json.{dead}.abc123.tmp"
    old_style = tmp_path / ".x1.json.k2j3h4.tmp"  # written before the PID was in the name
    busy = tmp_path / f".x2.json.{live}.def456.tmp"
    for path in (orphan, old_style, busy):
        path.write_text("half a result")
    assert sorted(clean_orphans(tmp_path)) == sorted([orphan, old_style])
    assert files(tmp_path) == [busy.name]


def test_reproduce_cleans_orphans_in_its_folder(tmp_path, toy):
    folder = tmp_path / "quick" / "toy"
    folder.mkdir(parents=True)
    orphan = folder / f".x0.json.{_dead_pid()}.zzz.tmp"
    orphan.write_text("{")
    toy()
    reproduce("toy", "quick", tmp_path, progress=False)
    assert files(folder) == ["x0.json", "x1.json", "x2.json"]


def test_atomic_write_syncs_the_file_and_then_its_folder(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append("dir" if os.path.isdir(f"/proc/self/fd/{fd}") else "file")
        real_fsync(fd)

    monkeypatch.setattr(cnap_io.os, "fsync", fsync)
    atomic_write_json(tmp_path / "r.json", {"a": 1})
    assert synced == ["file", "dir"]  # the rename itself is made durable
    assert read_json(tmp_path / "r.json") == {"a": 1} and files(tmp_path) == ["r.json"]


def test_a_write_interrupted_before_the_rename_leaves_only_a_temporary_file(tmp_path, monkeypatch):
    def crash(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(cnap_io.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_json(tmp_path / "r.json", {"a": 1})
    assert files(tmp_path) == []  # cleaned up by the writer itself when it can
