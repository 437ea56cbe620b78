"""Atomic writes: one writer for every file kind; a failed write leaves the previous file."""

import numpy as np
import pytest

from mem_maniskill.fileio import save_atomic, write_json_atomic


def test_save_atomic_keeps_the_suffix_for_savers_that_append_theirs(tmp_path):
    path = tmp_path / "maps.npz"
    save_atomic(path, lambda tmp: np.savez_compressed(tmp, a=np.arange(3)))
    assert np.load(path)["a"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.npz"]


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "state.json"
    write_json_atomic(path, {"step": 1})

    def broken(tmp):
        tmp.write_text('{"step": ')
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        save_atomic(path, broken)
    assert path.read_text().replace(" ", "").replace("\n", "") == '{"step":1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]
