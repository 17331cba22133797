"""crowdnav_mz.files.write_atomically: all or nothing, permissions, and the umask left alone."""

import os

import pytest

from crowdnav_mz.files import FileWriteError, write_atomically


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    try:
        yield
    finally:
        os.umask(old)


def test_a_new_file_gets_the_umask_and_nothing_touches_the_umask(tmp_path, umask_027, monkeypatch):
    def no_umask(*_):
        raise AssertionError("write_atomically changed the process umask")

    monkeypatch.setattr(os, "umask", no_umask)         # a thread may be creating files meanwhile
    target = tmp_path / "sub" / "new.json"
    write_atomically(target, lambda f: f.write(b"{}"))
    assert target.read_bytes() == b"{}"
    assert target.stat().st_mode & 0o777 == 0o640        # 0o666 less the umask 0o027
    assert sorted(p.name for p in target.parent.iterdir()) == ["new.json"]


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    target = tmp_path / "run.csv"
    target.write_bytes(b"old")
    target.chmod(0o600)
    write_atomically(target, lambda f: f.write(b"new"))
    assert target.read_bytes() == b"new" and target.stat().st_mode & 0o777 == 0o600


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"),
                                   RuntimeError("PytorchStreamWriter failed writing file\nmore")])
def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, error):
    target = tmp_path / "last.pt"
    target.write_bytes(b"old")

    def fails(f):
        f.write(b"partial")
        raise error

    with pytest.raises(FileWriteError, match=r"cannot write '.*last\.pt' \(is the disk full\?\)") as exc:
        write_atomically(target, fails)
    assert "\n" not in str(exc.value)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_other_errors_pass_through_and_clean_up(tmp_path):
    target = tmp_path / "x.json"

    def bug(f):
        raise KeyError("a bug, not a write failure")

    with pytest.raises(KeyError):
        write_atomically(target, bug)
    assert list(tmp_path.iterdir()) == []


def test_a_directory_that_cannot_be_made_is_named(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(FileWriteError, match=r"cannot write '.*file/x\.json'"):
        write_atomically(blocker / "x.json", lambda f: f.write(b""))
