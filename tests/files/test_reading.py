"""rollflap_ros.files.reading: only a regular file of bounded size is read, and opening never blocks."""
from __future__ import annotations

import os
import threading

import pytest

from rollflap_ros.files import FileRefused
from rollflap_ros.files.reading import open_regular, read_bytes, read_text


def test_a_regular_file_within_the_bound_is_read_whole(tmp_path):
    path = tmp_path / "f.txt"
    path.write_bytes("ψ = 1 rad\n".encode())
    assert read_text(path=path, max_bytes=100, what="the file") == "ψ = 1 rad\n"
    assert read_bytes(path=path, max_bytes=len(path.read_bytes()), what="the file") == path.read_bytes()


def test_a_larger_file_is_refused_with_both_sizes(tmp_path):
    path = tmp_path / "big"
    path.write_bytes(b"x" * 1001)
    with pytest.raises(FileRefused, match=r"big: 1001 bytes; the plan has at most 1000 bytes"):
        read_bytes(path=path, max_bytes=1000, what="the plan")


@pytest.mark.timeout(20)
def test_a_fifo_a_device_and_a_folder_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "a FIFO"), ("/dev/zero", "a device"), (tmp_path, "a folder")):
        with pytest.raises(FileRefused, match=f"{kind}, not a regular file"):
            read_bytes(path=path, max_bytes=1 << 20, what="the plan")


def test_a_link_is_followed_to_a_regular_file_but_not_to_a_device(tmp_path):
    (tmp_path / "real").write_text("a: 1\n")
    (tmp_path / "good").symlink_to(tmp_path / "real")
    (tmp_path / "bad").symlink_to("/dev/zero")
    assert read_text(path=tmp_path / "good", max_bytes=100, what="x") == "a: 1\n"
    with pytest.raises(FileRefused, match="a device"):
        read_text(path=tmp_path / "bad", max_bytes=100, what="x")


def test_missing_unreadable_and_non_utf8_files_say_why_without_quoting(tmp_path):
    with pytest.raises(FileRefused, match="cannot read the plan .*nope: No such file or directory"):
        read_text(path=tmp_path / "nope", max_bytes=100, what="the plan")
    path = tmp_path / "latin1"
    path.write_bytes(b"name: caf\xe9 secret\n")
    with pytest.raises(FileRefused, match=r"not UTF-8 text \(byte 9\)") as error:
        read_text(path=path, max_bytes=100, what="the plan")
    assert "secret" not in str(error.value)


def test_a_file_that_grows_past_the_bound_while_read_is_refused(tmp_path):
    path = tmp_path / "growing"
    path.write_bytes(b"x" * 10)
    with open_regular(path=path, max_bytes=10, what="x") as stream:
        with open(path, "ab") as more:
            more.write(b"y" * 10)
        assert len(stream.read(11)) == 11  # what read_bytes checks: it reads one byte past the bound
    done = threading.Event()

    def grow():
        with open(path, "ab") as more:
            more.write(b"z" * 100)
        done.set()

    path.write_bytes(b"x" * 10)
    original = os.fstat

    def fstat_then_grow(fd):  # the size is checked, then the file grows before it is read
        info = original(fd)
        grow()
        return info

    os.fstat = fstat_then_grow
    try:
        with pytest.raises(FileRefused, match="more than 10 bytes"):
            read_bytes(path=path, max_bytes=10, what="x")
    finally:
        os.fstat = original
    assert done.is_set()
