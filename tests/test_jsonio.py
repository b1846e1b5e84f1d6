"""JSON in and out: non-finite numbers both ways, numpy values, atomic files, JSON lines cut short."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fmu_falsifier.jsonio import JsonlAppender, dumps, plain, read_jsonl, write_json


def test_plain_data_and_non_finite_numbers():
    data = {1: np.float64("inf"), "a": np.arange(3), "b": (np.int64(2), -math.inf, math.nan), "p": Path("x/y"),
            "t": np.bool_(True)}
    assert plain(data) == {"1": "inf", "a": [0, 1, 2], "b": [2, "-inf", None], "p": "x/y", "t": True}
    assert plain(data, nonfinite="null")["b"] == [2, None, None]
    assert plain({"o": object()}, unknown=lambda o: "obj") == {"o": "obj"}
    assert json.loads(dumps({"x": math.inf}, indent=None)) == {"x": "inf"}


def test_write_json_is_whole_and_leaves_no_temporary(tmp_path):
    path = write_json(tmp_path / "r.json", {"x": [1.5, math.nan]}, indent=1)
    assert json.loads(path.read_text()) == {"x": [1.5, None]} and path.read_text().endswith("\n")
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_jsonl_drops_a_line_cut_short(tmp_path):
    path = tmp_path / "rows.jsonl"
    with JsonlAppender(path) as out:
        out.write({"run": 0, "robustness": math.inf})
    path.write_text(path.read_text() + '{"run": 1, "robu')          # a kill in the middle of a write
    assert read_jsonl(path) == [{"run": 0, "robustness": None}]
    with JsonlAppender(path) as out:
        out.write({"run": 2})
    assert read_jsonl(path) == [{"run": 0, "robustness": None}, {"run": 2}]
    assert read_jsonl(tmp_path / "none.jsonl") == []
