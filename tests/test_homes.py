"""`mavformation homes`: every start slot as a geodetic home, in the forms SITL launchers take."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from mavformation.cli import main
from mavformation.frames import geodetic_to_ned, ned_to_enu
from mavformation.mission import load_mission
from mavformation.preflight import start_slots_xy
from tests.support import MISSIONS

U_TRAP = MISSIONS / "u_trap.toml"


def _out(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(["homes", str(U_TRAP), *args]) == 0
    return capsys.readouterr().out


def test_every_home_maps_back_onto_its_start_slot(capsys: pytest.CaptureFixture[str]) -> None:
    mission = load_mission(U_TRAP)
    rows = json.loads(_out(capsys, "--format", "json"))
    assert [r["slot"] for r in rows] == list(range(7)) and [r["sysid"] for r in rows] == list(range(1, 8))
    lat, lon, alt = (np.array([r[k] for r in rows]) for k in ("lat_deg", "lon_deg", "alt_m"))
    xy, up = ned_to_enu(geodetic_to_ned(lat, lon, alt, mission.vehicles.home))
    np.testing.assert_allclose(xy, start_slots_xy(mission), atol=1e-3)  # the 8-decimal rounding: ~1 mm
    np.testing.assert_allclose(up, 0.0, atol=1e-3)


def test_the_launcher_forms_carry_one_line_per_instance(capsys: pytest.CaptureFixture[str]) -> None:
    table = json.loads(_out(capsys, "--format", "json"))
    px4 = _out(capsys, "--format", "px4").splitlines()
    ardupilot = _out(capsys, "--format", "ardupilot").splitlines()
    assert len(px4) == len(ardupilot) == 7
    for row, env, cli in zip(table, px4, ardupilot, strict=True):
        assert env.startswith(f"PX4_HOME_LAT={row['lat_deg']:.8f} PX4_HOME_LON={row['lon_deg']:.8f} "
                              f"PX4_HOME_ALT={row['alt_m']:.2f}")
        assert re.match(rf"--home {row['lat_deg']:.8f},{row['lon_deg']:.8f},{row['alt_m']:.2f},0 "
                        rf"--sysid {row['sysid']}\b", cli)
    assert "| slot | sysid |" in _out(capsys)


def test_a_fleet_file_names_the_sysids(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fleet = tmp_path / "fleet.toml"
    fleet.write_text("".join(f'[[vehicle]]\nsysid = {11 + k}\nendpoint = "udpin://0.0.0.0:{14540 + k}"\n'
                             f'flavour = "px4"\nslot = {k}\n' for k in range(7)))
    rows = json.loads(_out(capsys, "--format", "json", "--fleet", str(fleet)))
    assert [r["sysid"] for r in rows] == list(range(11, 18))
