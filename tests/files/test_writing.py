"""rollflap_ros.files.writing: outputs never follow a symbolic link and never replace a file unless asked."""
from __future__ import annotations

import os
import stat

import pytest

from rollflap_ros.files import FileRefused
from rollflap_ros.files.writing import check_output, create_file, write_file


def _planted(tmp_path):
    """A target outside the output folder, a link to it and a dangling link, in folder ``out``."""
    outside = tmp_path / "outside.txt"
    outside.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    (out / "link").symlink_to(outside)
    (out / "dangling").symlink_to(tmp_path / "created-through-link")
    return outside, out


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_link_is_never_written_through_or_replaced(tmp_path, overwrite):
    outside, out = _planted(tmp_path)
    before = os.stat(outside)
    for name in ("link", "dangling"):
        with pytest.raises(FileRefused, match="is a symbolic link; refusing to write through or replace it"):
            write_file(path=out / name, data="evil", overwrite=overwrite)
        with pytest.raises(FileRefused, match="is a symbolic link"):
            create_file(path=out / name, overwrite=overwrite)
        assert (out / name).is_symlink()
    assert outside.read_text() == "precious" and os.stat(outside).st_mtime_ns == before.st_mtime_ns
    assert not (tmp_path / "created-through-link").exists()
    assert sorted(p.name for p in out.iterdir()) == ["dangling", "link"]  # no temporary file left behind


def test_an_existing_file_needs_overwrite_and_is_then_replaced_whole(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("old")
    with pytest.raises(FileRefused, match=r"params.yaml exists \(give --overwrite to replace it\)"):
        write_file(path=path, data="new", overwrite=False)
    with pytest.raises(FileRefused, match="give --overwrite"):
        create_file(path=path, overwrite=False)
    assert path.read_text() == "old"
    write_file(path=path, data="new ψ", overwrite=True)
    assert path.read_text(encoding="utf-8") == "new ψ"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    with create_file(path=path, overwrite=True) as stream:
        stream.write(b"streamed")
    assert path.read_bytes() == b"streamed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_a_new_file_is_created_and_a_folder_or_missing_parent_refused(tmp_path):
    write_file(path=tmp_path / "new.bin", data=b"\x00\x01", overwrite=False)
    assert (tmp_path / "new.bin").read_bytes() == b"\x00\x01"
    with pytest.raises(FileRefused, match="is a folder; give a file name"):
        write_file(path=tmp_path, data="x", overwrite=True)
    with pytest.raises(FileRefused, match="no folder"):
        check_output(path=tmp_path / "nope" / "f", overwrite=False)
    with pytest.raises(FileRefused, match="not a regular file"):
        os.mkfifo(tmp_path / "fifo")
        write_file(path=tmp_path / "fifo", data="x", overwrite=True)


def test_a_file_that_appears_while_it_is_written_is_not_replaced(tmp_path, monkeypatch):
    path = tmp_path / "race.txt"
    real_link = os.link

    def link_after_a_rival(src, dst):  # someone creates the output between the check and the move
        with open(dst, "w") as rival:
            rival.write("rival")
        return real_link(src, dst)

    monkeypatch.setattr(os, "link", link_after_a_rival)
    with pytest.raises(FileRefused, match="exists"):
        write_file(path=path, data="mine", overwrite=False)
    assert path.read_text() == "rival"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["race.txt"]


def test_a_link_planted_between_the_check_and_the_creation_is_not_followed(tmp_path, monkeypatch):
    outside = tmp_path / "outside"
    path = tmp_path / "rec.mcap"
    import rollflap_ros.files.writing as writing

    real_check = writing.check_output

    def check_then_plant(**kwargs):
        result = real_check(**kwargs)
        path.symlink_to(outside)
        return result

    monkeypatch.setattr(writing, "check_output", check_then_plant)
    with pytest.raises(FileRefused, match="appeared while it was being created"):
        create_file(path=path, overwrite=False)
    assert not outside.exists()
