"""param.txt intrinsics: a refusal names the file it is about, in English and 简体中文."""

from __future__ import annotations

import pytest

from calib_core import catalog
from calib_core.errors import InvalidInputError
from calib_core.formats import read_param_txt


@pytest.mark.parametrize(("content", "code"), [
    ("600 0 20\n0 605 15\n", "err_param_txt_count"),
    ("600 0 x\n", "err_param_txt_numbers"),
])
def test_a_bad_param_txt_names_its_file_in_both_languages(tmp_path, content, code):
    p = tmp_path / "left_cam_intrinsics.txt"
    p.write_text(content)
    with pytest.raises(InvalidInputError) as info:
        read_param_txt(p)
    body = info.value.to_dict()
    assert body["message_code"] == code
    assert body["params"]["file"] == "left_cam_intrinsics.txt"
    for lang in ("en", "zh-CN"):
        assert "left_cam_intrinsics.txt" in catalog.render_item(body, lang), lang
    if code == "err_param_txt_count":
        assert "got 6" in catalog.render_item(body, "en")


def test_text_input_names_the_given_file():
    with pytest.raises(InvalidInputError) as info:
        read_param_txt("1 2 3\n", name="upload.txt")
    assert "upload.txt" in catalog.render_item(info.value.to_dict(), "zh-CN")
