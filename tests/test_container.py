"""keylfd.data.container.atomic_write: the one atomic write every saved file goes through."""

import pytest

from keylfd.data.container import atomic_write


def test_writes_the_whole_file_and_creates_the_directory(tmp_path):
    out = atomic_write(tmp_path / "new" / "f.bin", lambda fh: fh.write(b"abc"))
    assert out.read_bytes() == b"abc" and list(out.parent.iterdir()) == [out]


def test_a_failing_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")

    def fail(fh):
        fh.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]
