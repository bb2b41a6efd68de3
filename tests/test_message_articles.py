"""Messages whose noun is filled in take the right indefinite article (review 22: "--item
snack_box is a unknown item"; the same builder pattern said "a OpenEXR file" and "expected a item
file"). The CLI case is in tests/test_evaluate_cli.py (the split contradiction)."""

from __future__ import annotations

import pytest

from gentlegrasp.depthio import read_png_header
from gentlegrasp.errors import ConfigError, UserError, a_or_an
from gentlegrasp.io import read_text_file


@pytest.mark.parametrize(
    ("phrase", "expected"),
    [
        ("unknown item", "an unknown item"),
        ("train item", "a train item"),
        ("OpenEXR", "an OpenEXR"),
        ("item file", "an item file"),
        ("intrinsics", "an intrinsics"),
        ("PNG file", "a PNG file"),
        ("uint8 PNG", "a uint8 PNG"),
        ("user item", "a user item"),
        ("one-line file", "a one-line file"),
        ("'x' key", "a 'x' key"),
        ("'e' key", "an 'e' key"),
    ],
)
def test_a_or_an(phrase, expected):
    assert a_or_an(phrase) == expected


def test_an_openexr_file_where_a_png_is_expected(tmp_path):
    f = tmp_path / "d.png"
    f.write_bytes(b"v/1\x01" + bytes(60))
    with pytest.raises(UserError) as exc:
        read_png_header(f, "--stiffness")
    assert str(exc.value).endswith("expected a PNG file, got an OpenEXR file")


def test_a_folder_where_an_item_file_is_expected(tmp_path):
    with pytest.raises(ConfigError) as exc:
        read_text_file(tmp_path, what="item file")
    assert str(exc.value) == f"{tmp_path}: is a directory, expected an item file"
