"""`mavformation bench formation` runs headless through cli.main: the table, the notes and the records."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavformation.cli import main

LISTED_KEYS = {"mission", "shape_mode", "follower_law", "is_default_law", "success", "max_dpf_m",
               "mean_dpf_m", "min_clearance_m", "min_separation_m", "duration_s"}


def test_bench_formation_prints_the_table_and_writes_the_listed_keys(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "formation.json"
    argv = ["bench", "formation", "--mission", "stair_corridor", "--law", "target", "--json", str(out)]
    assert main(argv) == 0  # the default law flies corridor mode successfully
    text = capsys.readouterr().out
    assert "certified footprint clearance" in text and "UNCERTIFIED footprint clearance" in text
    assert "peak δpf" in text and "its footprint is NOT" in text
    records = json.loads(out.read_text(encoding="utf-8"))
    runs = [(r["shape_mode"], r["follower_law"]) for r in records]
    assert runs == [("corridor", "target"), ("paper", "target")]
    for record in records:
        assert set(record) >= LISTED_KEYS
        assert record["is_default_law"] and record["certified"] == (record["shape_mode"] == "corridor")
    corridor, paper = records
    assert corridor["success"] and corridor["max_dpf_m"] <= 0.5  # the target for the default law
    assert corridor["min_clearance_m"] >= 0.8 - 0.3 and corridor["min_separation_m"] >= 1.5
    # the flown hull stays within the tracking margin of the certified r_safe
    assert corridor["min_footprint_clearance_m"] >= 0.8 - 0.3
    assert paper["min_separation_m"] >= 1.5  # the paper mode's scale floor keeps d_sep
    assert corridor["s_perp_dips"] == 5 and corridor["replans"] == 0
