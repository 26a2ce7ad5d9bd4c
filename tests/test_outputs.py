"""Outputs whole or marked incomplete: atomic files, manifests, the folder lock, fallbacks and
resumable parts (fes_mujoco.files, fes_mujoco.studies.io), in-process."""

from __future__ import annotations

import errno
import json
import os
import stat

import pytest

from fes_mujoco import files
from fes_mujoco.errors import InputError, OutputError
from fes_mujoco.studies.io import (
    JsonList,
    OutputFolder,
    PartStore,
    json_bytes,
    trusted_manifest,
    verify_folder,
)


def _leftovers(folder):
    return [p for p in folder.rglob(f"{files.TMP_PREFIX}*")]


def test_atomic_write_replaces_a_regular_file_with_the_umask_mode(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    files.atomic_write(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~files._umask()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("kind", ["symlink", "folder", "fifo", "device"])
def test_atomic_write_refuses_what_is_not_a_regular_file(tmp_path, kind):
    target = tmp_path / "out.json"
    if kind == "symlink":
        (tmp_path / "real.json").write_text("keep")
        target.symlink_to(tmp_path / "real.json")
    elif kind == "folder":
        target.mkdir()
    elif kind == "fifo":
        os.mkfifo(target)
    else:
        target = __import__("pathlib").Path("/dev/full")
    with pytest.raises(OutputError, match="writes only over a regular file"):
        files.atomic_write(target, "x")
    if kind == "symlink":
        assert target.is_symlink() and (tmp_path / "real.json").read_text() == "keep"
    assert _leftovers(tmp_path) == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "t.json"
    target.write_text("good")
    with pytest.raises(RuntimeError), files.atomic_open(target) as f:
        f.write(b"half")
        raise RuntimeError("disk gone")
    assert target.read_text() == "good" and _leftovers(tmp_path) == []


def test_write_or_fallback_saves_to_the_temporary_folder_and_names_it(tmp_path, monkeypatch):
    monkeypatch.setattr(files.tempfile, "tempdir", str(tmp_path / "sys_tmp"))
    (tmp_path / "sys_tmp").mkdir()
    out = tmp_path / "out"
    out.mkdir()
    real_replace = os.replace

    def full(src, dst):  # the output folder's disk is full
        if os.path.dirname(dst) == str(out):
            raise OSError(errno.ENOSPC, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", full)
    with pytest.raises(OutputError, match=r"could not write .*results.json: No space left on "
                       r"device; saved the results in .*sys_tmp/fes-mujoco-results-.*\.json "
                       "instead") as exc:
        files.write_or_fallback(out / "results.json", lambda p: p.write_text('{"runs": 1}'),
                                "the results")
    saved = exc.value.fallback
    assert json.loads(open(saved).read()) == {"runs": 1}
    assert _leftovers(out) == []


def test_manifest_lifecycle_and_earlier_files(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, "first") as folder:
        assert json.loads((out / "run.json").read_text())["status"] == "running"
        folder.write_json("a.json", {"v": 1})
        folder.write_text("sub/b.md", "one")
    doc = trusted_manifest(out)
    assert doc["status"] == "complete" and set(doc["files"]) == {"a.json", "sub/b.md"}
    assert doc["files"]["a.json"]["sha256"] == files.sha256_file(out / "a.json")
    # a second run writes only a.json: b.md stays while it runs, and goes when it completes
    folder = OutputFolder(out, "second").open()
    folder.write_json("a.json", {"v": 2})
    running = json.loads((out / "run.json").read_text())
    assert running["status"] == "running" and running["earlier_files"] == ["sub/b.md"]
    assert (out / "sub" / "b.md").exists()
    assert verify_folder(out)[1][0].endswith("was stopped before it completed, or is still "
                                             "running")
    folder.complete()
    assert not (out / "sub" / "b.md").exists()
    assert set(trusted_manifest(out)["files"]) == {"a.json"}


def test_an_exception_marks_the_folder_failed_and_readers_refuse_it(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ZeroDivisionError), OutputFolder(out, "x") as folder:
        folder.write_json("a.json", [1])
        1 / 0  # noqa: B018
    doc, problems = verify_folder(out)
    assert doc["status"] == "failed" and "ZeroDivisionError" in doc["error"]
    with pytest.raises(InputError, match="incomplete: its run .* failed: ZeroDivisionError"):
        trusted_manifest(out)


def test_a_changed_file_is_not_trusted(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out) as folder:
        folder.write_json("a.json", [1])
    (out / "a.json").write_text("[2]")
    with pytest.raises(InputError, match="sha256 differs"):
        trusted_manifest(out)


def test_the_lock_refuses_a_second_writer_and_is_released(tmp_path):
    out = tmp_path / "out"
    first = OutputFolder(out, "fes-mujoco validate --out out").open()
    with pytest.raises(OutputError, match=r"being written by another fes-mujoco run \(pid "
                       rf"{os.getpid()}.*validate --out out\)"):
        OutputFolder(out, "second").open()
    first.complete()
    OutputFolder(out, "third").open().complete()  # free again


def test_a_foreign_run_json_is_not_replaced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text("my notes")
    with pytest.raises(InputError, match="run.json.*not valid JSON.*choose another output"):
        OutputFolder(out).open()
    assert (out / "run.json").read_text() == "my notes"


def test_leftover_temporary_files_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    (out / "recordings").mkdir(parents=True)
    junk = out / "recordings" / f"{files.TMP_PREFIX}x.rrd.abc.rrd"
    junk.write_bytes(b"half")
    with OutputFolder(out):
        pass
    assert not junk.exists()


def test_a_folder_that_cannot_be_written_is_refused_before_work(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="cannot create the output folder .*not a folder"):
        OutputFolder(tmp_path / "file" / "out").open()
    with pytest.raises(OutputError, match="is a regular file, not a folder"):
        OutputFolder(tmp_path / "file").open()
    with pytest.raises(OutputError, match=r"MB free .* about \d+ MB needed"):
        OutputFolder(tmp_path / "big", need_bytes=1 << 62).open()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused_before_work(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="cannot write in the output folder"):
            OutputFolder(ro).open()
    finally:
        ro.chmod(0o755)


# ---- resumable parts
def test_parts_complete_ones_are_kept_the_rest_redone(tmp_path):
    store = PartStore(tmp_path)
    meta = {"subject": "s01", "seed": 0}
    with store.part("s01-seed0", meta) as part:
        part.write_json("result.json", {"mae": 1.0})
        part.write_bytes("trace.bin", b"\x00\x01")
    assert store.is_complete("s01-seed0", meta)
    assert store.load_json("s01-seed0", "result.json") == {"mae": 1.0}
    assert not store.is_complete("s01-seed0", {"subject": "s01", "seed": 1})  # other work
    # an attempt that dies in the middle stays incomplete and is not trusted
    with pytest.raises(KeyboardInterrupt), store.part("s02-seed0", meta) as part:
        part.write_json("result.json", {"mae": 2.0})
        raise KeyboardInterrupt
    assert not store.is_complete("s02-seed0")
    assert store.complete_keys() == ["s01-seed0"]
    with pytest.raises(InputError, match="not complete"):
        store.load_json("s02-seed0", "result.json")
    # a file changed after the part completed: not trusted any more
    (tmp_path / "parts" / "s01-seed0" / "trace.bin").write_bytes(b"\x00\x02")
    assert not store.is_complete("s01-seed0", meta)
    assert store.is_complete("s01-seed0", meta, verify=False)
    # redoing a part replaces the earlier attempt wholesale
    with store.part("s02-seed0", meta) as part:
        part.write_json("other.json", [])
    assert sorted(p.name for p in (tmp_path / "parts" / "s02-seed0").iterdir()) == [
        "other.json", "part.json"]


@pytest.mark.parametrize("key", ["../x", "a/b", "", ".hidden", "x" * 200])
def test_part_keys_are_plain_names(tmp_path, key):
    with pytest.raises(ValueError, match="part key"), PartStore(tmp_path).part(key):
        pass


@pytest.mark.parametrize("target, message", [
    ("/dev/full", "--json /dev/full is a character device"),
    ("link", "is a symbolic link"), ("folder", "is a folder"),
])
def test_cli_refuses_an_output_that_is_not_a_regular_file_before_work(tmp_path, target,
                                                                      message, capsys,
                                                                      monkeypatch):
    from fes_mujoco import cli
    from fes_mujoco.studies import runner

    monkeypatch.setattr(runner, "execute", lambda *a, **k: pytest.fail("ran before the check"))
    if target == "link":
        (tmp_path / "real.json").write_text("keep")
        (tmp_path / "link").symlink_to(tmp_path / "real.json")
    elif target == "folder":
        (tmp_path / "folder").mkdir()
    path = target if target.startswith("/") else str(tmp_path / target)
    assert cli.main(["run", "--strides", "1", "--json", path]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert cli.main(["run", "--json", str(tmp_path / "a"), "--rrd", str(tmp_path / "a")]) == 2


def test_a_json_list_written_item_by_item_is_json_bytes_of_the_whole_list(tmp_path):
    """results.json rewritten after each run from items encoded once: byte for byte what
    json_bytes writes of the whole list, empty, nested, non-finite, with newlines and
    non-ASCII in strings, and after an item changes in place (refresh)."""
    items = [{"a": 1.5, "b": [1, float("nan"), {"c": "x\ny", "d": "µ°"}], "e": []},
             {"t": {"wall_s": float("inf"), "loop": "compiled"}, "m": {}},
             [0.1, [2, [3.0]], None, True]]
    saved = JsonList()
    assert saved.bytes() == json_bytes([])
    for i, item in enumerate(items):
        saved.append(item)
        assert saved.bytes() == json_bytes(items[:i + 1])
    items[0]["b"][2]["c"] = "changed\n"
    assert saved.bytes() != json_bytes(items)  # encoded once: refresh says it changed
    saved.refresh(0)
    assert saved.bytes() == json_bytes(items)
    with OutputFolder(tmp_path / "out", "test") as folder:
        folder.write_json("results.json", saved)
    assert json.loads((tmp_path / "out" / "results.json").read_text())[0]["b"][1] is None
