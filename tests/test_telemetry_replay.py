"""tlog -> Rerun replay: a real third-party tlog (written by pymavlink's own logfile mechanism over a
loopback TCP link) replays without error, and the recording holds exactly the tlog's values."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("RERUN_ANALYTICS", "0")

from mavformation.cli import main
from mavformation.config import FormationConfig, nominal_reference_point
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.telemetry.replay import FormationContext, load_tlog, replay
from tests.support import LineReader, free_tcp_port, tcp_listeners
from tests.telemetry_cases import (
    EDGES,
    NOMINAL,
    PX4_OFFBOARD,
    entity_paths,
    read_rows,
    write_third_party_tlog,
)


@pytest.fixture(scope="module")
def third_party(tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[Path, dict[int, list[tuple[int, float, float, float]]]]:
    path = tmp_path_factory.mktemp("tlog") / "mavutil.tlog"
    return path, write_third_party_tlog(path)


@pytest.mark.integration
def test_replay_cli_reproduces_positions_setpoints_and_events(third_party, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    tlog, sent = third_party
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(tlog), "--rerun", "save", str(out)]) == 0
    paths = entity_paths(out)
    for s in sent:
        assert {f"/world/uav/{s}/pos", f"/world/uav/{s}/vel"} <= paths
    assert "/world/trails" in paths
    assert {"/events", "/metrics/separation", "/metrics/link/age", "/world/uav/1/setpoint"} <= paths
    for s, rows in sent.items():
        t, cells = read_rows(out, f"/world/uav/{s}/pos", "Points2D:positions")
        expected = np.array(rows)
        np.testing.assert_allclose(t, expected[:, 0] / 1000.0, atol=1e-9)  # vehicle clock timeline
        xy = np.array([c[0] for c in cells])
        np.testing.assert_allclose(xy, expected[:, [2, 1]], rtol=1e-6, atol=1e-4)  # east, north
    _, sp = read_rows(out, "/world/uav/1/setpoint", "Points2D:positions")
    np.testing.assert_allclose(np.array([c[0] for c in sp]), [[r[2], r[1]] for r in sent[1]], atol=1e-4)
    _, texts = read_rows(out, "/events", "TextLog:text")
    flat = [x for c in texts for x in c]
    assert "uav3: low battery" in flat
    assert any(x.startswith("uav3: ack ") and "ACCEPTED" in x for x in flat)
    assert "uav3: command MAV_CMD_COMPONENT_ARM_DISARM from 245" in flat
    assert "uav1: mode offboard" in flat and "uav1: armed" in flat and "uav2: mode position" in flat


@pytest.mark.integration
def test_replay_with_formation_recomputes_dpf_and_shape(third_party, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    tlog, sent = third_party
    config = FormationConfig(positions_m=NOMINAL, leaders=(0, 1, 2), edges=EDGES)
    graph = build_graph(build_shape(config))
    sysids = tuple(sent)
    context = FormationContext(sysids=sysids, leader_sysids=sysids[:3],
                               edges=tuple((sysids[a], sysids[b]) for a, b in EDGES), graph=graph,
                               offsets_m=NOMINAL - nominal_reference_point(config))
    out = tmp_path / "formation.rrd"
    rec = rr.RecordingStream("mavformation", recording_id="test-formation")
    rec.save(str(out))
    counts = replay(load_tlog(tlog), rec, context, rate_hz=200.0)
    rec.disconnect()
    assert counts["grid"] > 5
    _, dpf = read_rows(out, "/metrics/dpf", "Scalars:scalars")
    # the flown positions are exact affine images, but sampled at slightly different receive times
    # and interpolated: δpf stays near zero while the formation moves 0.5 m per step
    assert max(abs(row[0]) for row in dpf) < 0.3
    _, scale = read_rows(out, "/metrics/scale", "Scalars:scalars")
    s_perp = np.array([row[0] for row in scale])
    assert np.all((s_perp > 0.55) & (s_perp < 1.02))
    assert np.all(np.diff(s_perp) < 0.02)  # squeezing: non-increasing up to interpolation noise
    _, edges = read_rows(out, "/world/formation/edges", "LineStrips2D:strips")
    assert all(len(row) == len(EDGES) for row in edges)


def test_load_tlog_counts_sequence_gaps_as_loss(tmp_path: Path) -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    from mavformation.telemetry.tlog import TlogWriter

    mav = mavlink2.MAVLink(None, srcSystem=4, srcComponent=1)
    with TlogWriter(tmp_path / "gaps.tlog") as writer:
        for k in range(20):
            frame = mav.local_position_ned_encode(50 * k, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav)
            mav.seq = (mav.seq + 1 + (1 if k % 2 else 0)) % 256  # every other step skips one seq
            writer.write(frame, timestamp_us=1_700_000_000_000_000 + 50_000 * k)
    contents = load_tlog(tmp_path / "gaps.tlog")
    lost = contents.seq_lost[4].array()[:, 0]
    assert lost.sum() == 9  # 19 gaps after the first message, every other one skips a seq


@pytest.mark.integration
def test_replay_with_a_mission_adds_world_formation_and_signals(third_party, tmp_path: Path) -> None:  # type: ignore
    tlog, _ = third_party
    mission = Path(__file__).resolve().parents[1] / "missions" / "u_trap.toml"
    out = tmp_path / "mission.rrd"
    argv = ["replay", str(tlog), "--mission", str(mission), "--rate", "200", "--rerun", "save", str(out)]
    assert main(argv) == 0
    paths = entity_paths(out)
    assert {"/world/obstacles/polygons", "/world/obstacles_inflated/polygons", "/world/start_goal",
            "/world/bounds", "/world/formation/edges"} <= paths
    _, dpf = read_rows(out, "/metrics/dpf", "Scalars:scalars")
    assert len(dpf) > 5 and max(row[0] for row in dpf) < 0.3  # the flown shapes are affine images
    _, clearance = read_rows(out, "/metrics/clearance", "Scalars:scalars")
    assert all(np.isfinite(row[0]) and row[0] >= 0.0 for row in clearance)


@pytest.mark.integration
def test_replay_serve_listens_on_loopback_until_interrupted(third_party) -> None:  # type: ignore
    import signal
    import subprocess
    import sys

    tlog, _ = third_party
    port = free_tcp_port()
    argv = [sys.executable, "-m", "mavformation.cli", "replay", str(tlog), "--rerun", "serve", str(port)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        reader = LineReader(proc.stdout)
        reader.until("press Ctrl-C to stop", timeout_s=120.0)  # after the URL, the counts and the figures
        assert tcp_listeners(port) == {"127.0.0.1"}
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.integration
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # `rerun --save` streams, writes no footer
def test_replay_connect_streams_to_a_listening_rerun(third_party, tmp_path: Path) -> None:  # type: ignore
    """`--rerun connect URL`: the recording goes to a running Rerun (here `rerun --save`, which writes
    what it receives to a file), complete and with the tlog's values."""
    import signal
    import subprocess

    from mavformation.telemetry.targets import rerun_cli

    tlog, sent = third_party
    port, out = free_tcp_port(), tmp_path / "received.rrd"
    argv = [str(rerun_cli()), "--save", str(out), "--bind", "127.0.0.1", "--port", str(port)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})
    try:
        LineReader(proc.stderr).until("Listening for gRPC connections", timeout_s=60.0)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        assert main(["replay", str(tlog), "--rerun", "connect", url]) == 0
    finally:
        proc.send_signal(signal.SIGINT)  # rerun --save ends its file on Ctrl-C
        proc.wait(timeout=20)
    for s, rows in sent.items():
        t, cells = read_rows(out, f"/world/uav/{s}/pos", "Points2D:positions")
        np.testing.assert_allclose(t, np.array(rows)[:, 0] / 1000.0, atol=1e-9)
        np.testing.assert_allclose([c[0] for c in cells], np.array(rows)[:, [2, 1]], rtol=1e-6, atol=1e-4)


def test_vehicles_booted_at_different_times_share_the_time_timeline(tmp_path: Path) -> None:
    """Real vehicles power up minutes apart: replay lines their boot clocks up by receive time."""
    from pymavlink.dialects.v20 import common as mavlink2

    from mavformation.telemetry.tlog import TlogWriter

    booted_ms = {1: 0, 2: -123_456, 3: -200}  # booted 123 s and 0.2 s before vehicle 1
    mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in booted_ms}
    with TlogWriter(tmp_path / "fleet.tlog") as writer:
        for k in range(30):
            for s, mav in mavs.items():
                frames = [mav.local_position_ned_encode(50 * k - booted_ms[s], k, s, -5, 0, 0, 0)]
                if k == 10 and s == 2:
                    frames.append(mav.statustext_encode(6, b"hello"))
                for msg in frames:
                    writer.write(bytes(msg.pack(mav)), timestamp_us=1_700_000_000_000_000 + 50_000 * k)
                    mav.seq = (mav.seq + 1) % 256
    out = tmp_path / "fleet.rrd"
    assert main(["replay", str(tmp_path / "fleet.tlog"), "--rerun", "save", str(out)]) == 0
    t1, _ = read_rows(out, "/world/uav/1/pos", "Points2D:positions")
    t2, _ = read_rows(out, "/world/uav/2/pos", "Points2D:positions")
    t3, _ = read_rows(out, "/world/uav/3/pos", "Points2D:positions")
    np.testing.assert_allclose(t2, t1, atol=1e-3)  # shifted by 123.456 s onto vehicle 1's clock
    np.testing.assert_allclose(t3, t1 + 0.2, atol=1e-9)  # 0.2 s apart: left as reported
    t_ev, texts = read_rows(out, "/events", "TextLog:text")
    assert t_ev[[row == ["uav2: hello"] for row in texts].index(True)] == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize(("content", "why"), [
    (b"", "is empty"),
    (bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)), "no MAVLink records"),
])
def test_replay_of_an_empty_or_garbage_file_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        content: bytes, why: str) -> None:
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(content)
    out = tmp_path / "bad.rrd"
    assert main(["replay", str(bad), "--rerun", "save", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0] and str(bad) in err[0], err
    assert not out.exists()  # no empty recording left behind


def test_replay_of_a_tlog_without_positions_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    from mavformation.telemetry.tlog import TlogWriter

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(tmp_path / "beats.tlog") as writer:
        for k in range(10):
            writer.write(bytes(mav.heartbeat_encode(2, 12, 129, PX4_OFFBOARD, 4).pack(mav)),
                         timestamp_us=1_700_000_000_000_000 + 100_000 * k)
    assert main(["replay", str(tmp_path / "beats.tlog"), "--rerun", "save", str(tmp_path / "b.rrd")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no LOCAL_POSITION_NED in 10 records" in err[0], err


@pytest.mark.integration  # the third-party tlog comes over loopback TCP
def test_a_truncated_tlog_replays_what_it_has_and_warns_with_the_offset(
        third_party, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:  # type: ignore[no-untyped-def]
    tlog, sent = third_party
    data = tlog.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 5])  # mid-record
    out = tmp_path / "cut.rrd"
    with caplog.at_level("WARNING"):
        assert main(["replay", str(cut), "--rerun", "save", str(out)]) == 0
    warned = [r.getMessage() for r in caplog.records if "truncated" in r.getMessage()]
    assert len(warned) == 1 and f"{cut}: truncated: the record at byte " in warned[0], warned
    offset = int(warned[0].split("at byte ")[1].split()[0])
    assert len(data) // 2 - 100 < offset <= len(data) // 2 + 5  # the last whole record ends there
    t, _ = read_rows(out, "/world/uav/1/pos", "Points2D:positions")
    assert 0 < t.size < len(sent[1])


@pytest.mark.integration  # the third-party tlog comes over loopback TCP
def test_replay_with_a_mission_rebuilds_the_plan_and_without_one_fits_the_view(third_party, tmp_path: Path
                                                                               ) -> None:  # type: ignore
    from mavformation.telemetry.replay import fitted_bounds

    tlog, sent = third_party
    mission = Path(__file__).resolve().parents[1] / "missions" / "u_trap.toml"
    out = tmp_path / "planned.rrd"
    assert main(["replay", str(tlog), "--mission", str(mission), "--rerun", "save", str(out)]) == 0
    paths = entity_paths(out)
    assert {"/world/plan/tape", "/world/plan/footprint", "/world/plan/tree_start", "/world/plan/raw",
            "/profile/scale", "/world/formation/targets", "/world/obstacles/polygons"} <= paths
    assert out.with_suffix(".rbl").is_file() and not RrdReader(str(out)).blueprints()
    # the same plan as the flight's: planning the mission again gives the same tape
    from mavformation.mission import load_mission
    from mavformation.runtime.prepare import prepare_flight

    tape = prepare_flight(load_mission(mission), clock=time.perf_counter).planned.tape
    assert tape is not None
    static = [c for c in RrdReader(str(out)).stream().to_chunks() if c.entity_path == "/world/plan/tape"]
    batch = static[0].to_record_batch()
    logged = np.array(batch.column(batch.schema.names.index("LineStrips2D:strips")).to_pylist()[0][0])
    np.testing.assert_allclose(logged, tape.xy_m, atol=1e-4)
    # without a mission: the view frames every vehicle with room to spare
    xmin, xmax, ymin, ymax = fitted_bounds(load_tlog(tlog))
    every = np.array([(e, n) for rows in sent.values() for _, n, e, _ in rows])
    assert xmin < every[:, 0].min() - 4 and xmax > every[:, 0].max() + 4
    assert ymin < every[:, 1].min() - 4 and ymax > every[:, 1].max() + 4
