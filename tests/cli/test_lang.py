"""The CLI in the operator's language: ``--lang`` on any command, else ``$GANTRYCAL_LANG``
(normalised as the server does), else English; ``--json`` stays the same machine-readable
English whatever the language (cli/say.py)."""

from __future__ import annotations

import json
import re

import pytest

from calib_core.simulate import RigConfig, simulate_session
from cli.main import main
from cli.say import pad, width

CJK = re.compile(r"[\u4e00-\u9fff]")


@pytest.fixture(autouse=True)
def _no_lang_env(monkeypatch):
    monkeypatch.delenv("GANTRYCAL_LANG", raising=False)


def test_a_refusal_in_chinese_keeps_its_json_body(tmp_path, capsys):
    missing = str(tmp_path / "absent.npy")
    assert main(["inspect", missing]) == 1
    assert capsys.readouterr().err.splitlines()[0].startswith("error: absent.npy: file not found")
    assert main(["--lang", "zh-CN", "inspect", missing]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("错误：absent.npy：找不到文件") and err[1].startswith("提示：")
    assert main(["inspect", missing, "--json"]) == 1
    en = json.loads(capsys.readouterr().out)
    assert main(["inspect", missing, "--json", "--lang", "zh"]) == 1
    assert json.loads(capsys.readouterr().out) == en  # same body, English message


def test_the_environment_sets_the_language_and_the_flag_wins(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("GANTRYCAL_LANG", "zh_CN.UTF-8")
    out = tmp_path / "board.svg"
    assert main(["board", "--out", str(out)]) == 0
    assert capsys.readouterr().err.strip() == f"已写入 {out}（A4 纵向，1:1）"
    assert main(["board", "--out", str(out), "--lang", "en"]) == 0
    assert capsys.readouterr().err.strip() == f"wrote {out} (A4 portrait, 1:1)"
    assert main(["registry", "list", "--store", "sqlite:///x"]) == 2  # a CommandError
    assert "--store 需要 postgresql://" in capsys.readouterr().err


def test_an_unknown_language_is_a_usage_error(capsys):
    assert main(["solve", "x", "--lang", "fr"]) == 2
    assert "argument --lang: unknown language 'fr': give en, zh-CN" in capsys.readouterr().err


def test_registry_and_db_tables_in_chinese(tmp_path, capsys):
    assert main(["db", "upgrade", "--data-dir", str(tmp_path), "--lang", "zh-CN"]) == 0
    assert "已执行 2 个迁移" in capsys.readouterr().out
    assert main(["--lang", "zh-CN", "registry", "list", "--data-dir", str(tmp_path)]) == 0
    head, none = capsys.readouterr().out.splitlines()
    assert head.split()[:3] == ["编号", "A", "机器人"] and none == "（没有标定）"
    assert main(["--lang", "zh-CN", "registry", "show", "7", "--data-dir", str(tmp_path)]) == 1
    assert capsys.readouterr().err.strip() == ("gantrycal registry show: 没有标定 '7'"
                                               "（见 `gantrycal registry list`）")


def test_the_solve_table_in_chinese_and_its_json_in_english(tmp_path, capsys):
    from calib_core.formats import write_bundle

    session, _ = simulate_session(3, config=RigConfig(width=364, height=272, fx=700.0,
                                                      fy=700.0))
    bundle = str(write_bundle(session, tmp_path / "b"))
    assert main(["--lang", "zh-CN", "solve", bundle]) == 0
    out = capsys.readouterr().out
    for label in ("四元数", "触碰点（残差", "工位点：", "诊断：", "验证（式 21", "→ 合格",
                  "用时："):
        assert label in out, label
    # no English sentence left: only names, numbers, units and the method/lift names
    text = re.sub(r"ZYX_intrinsic|gantrycal", "", out.replace(bundle, ""))
    words = set(re.findall(r"[A-Za-z]{3,}", text))
    assert words <= {"lsq", "plane", "cam", "tool", "RMS", "TCP", "ppm"}, words
    assert main(["--lang", "zh-CN", "solve", bundle, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["diagnostics"] and not any(CJK.search(dg["message"]) for dg in d["diagnostics"])


def test_tables_pad_by_terminal_columns():
    assert width("机器人") == 6 and pad("机器人", 8) == "机器人  " and pad("ab", 4, ">") == "  ab"


def test_inspect_table_says_the_kind_and_the_note_in_the_run_language(tmp_path, capsys):
    """The kind and the depth-map note come from the catalog; the JSON keeps the machine
    value and names the note's code."""
    import json

    import numpy as np
    import tifffile

    from cli.main import main

    path = tmp_path / "depth.tiff"
    tifffile.imwrite(path, np.full((8, 10), 0.5, dtype=np.float32))
    main(["inspect", str(path), "--lang", "zh-CN"])
    out = capsys.readouterr().out
    assert "深度图" in out and "相机内参" in out and "depth map" not in out
    main(["inspect", str(path), "--json"])
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "depth map" and info["note_code"] == "inspect_depth_needs_intrinsics"
