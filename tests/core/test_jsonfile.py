"""read_json: every way a user's JSON file can be wrong ends in the caller's error, naming it."""

import pytest

from ident.core.jsonfile import read_json


class MyError(ValueError):
    pass


def _read(path):
    return read_json(path, "thing file", lambda detail: MyError(f"{path}: {detail}"))


def test_reads_a_document(tmp_path):
    f = tmp_path / "a.json"
    f.write_text('{"x": [1, 2.5, null]}', encoding="utf-8")
    assert _read(f) == {"x": [1, 2.5, None]}


@pytest.mark.parametrize("content, words", [
    (b"{", "not valid JSON"),
    (b'{"x": NaN}', "NaN is not valid JSON"),
    (b'{"x": Infinity}', "Infinity is not valid JSON"),
    (b'{"\xff": 1}', "not UTF-8"),
    (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
])
def test_bad_content_is_the_callers_error(tmp_path, content, words):
    f = tmp_path / "bad.json"
    f.write_bytes(content)
    with pytest.raises(MyError, match=words) as err:
        _read(f)
    assert str(f) in str(err.value)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such thing file"):
        _read(tmp_path / "nope.json")
    with pytest.raises(MyError, match="a folder"):
        _read(tmp_path)
