"""MAVLink 2 signing on the ground side without sockets: key files, the codec's signing gate against
pymavlink's own signing, replay and forgery, timestamps that survive a run."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavformation.bridge.codec import Codec
from mavformation.bridge.signing import KeyFileError, SigningKey, new_key_file, now_ticks, read_key
from mavformation.cli import main


@pytest.fixture
def key(tmp_path: Path) -> SigningKey:
    path = tmp_path / "fleet.key"
    new_key_file(path)
    return SigningKey.from_file(path)


def _pymavlink_signer(secret: bytes, sysid: int = 1, link_id: int = 3) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = secret, link_id, True
    mav.signing.timestamp = now_ticks()
    return mav


def test_keys_new_writes_64_hex_characters_mode_0600(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "k"
    assert main(["keys", "new", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    text = path.read_text().strip()
    assert len(text) == 64 and bytes.fromhex(text) == read_key(path)
    assert main(["keys", "new", str(path)]) == 2  # never overwritten
    assert "already exists" in capsys.readouterr().err


def test_a_key_readable_by_others_is_refused_with_one_line(tmp_path: Path, key: SigningKey,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert key.path is not None
    key.path.chmod(0o640)
    with pytest.raises(KeyFileError, match="accessible by group/others"):
        read_key(key.path)
    assert main(["fly", "missions/u_trap.toml", "--signing-key", str(key.path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(key.path) in err[0] and "chmod 600" in err[0]
    key.path.chmod(0o600)
    key.path.write_text("abc\n")
    with pytest.raises(KeyFileError, match="64 hex characters"):
        read_key(key.path)


def test_signed_frames_interoperate_with_pymavlink_both_ways(key: SigningKey) -> None:
    ground = Codec(signing=key)
    vehicle = _pymavlink_signer(key.secret)
    frame = vehicle.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(vehicle)
    (msg,) = ground.parse_datagram(frame)  # the fast path, signed
    assert (msg.get_type(), msg.x, msg.z) == ("LOCAL_POSITION_NED", 1.0, -3.0)
    heartbeat = vehicle.heartbeat_encode(2, 12, 0, 0, 4).pack(vehicle)
    assert [m.get_type() for m in ground.parse_datagram(heartbeat)] == ["HEARTBEAT"]
    assert ground.stats.signed_in == 2
    checker = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    checker.signing.secret_key = key.secret
    out = ground.set_position_target_local_ned(1, time_boot_ms=5, type_mask=0, position_ned_m=(1, 2, 3))
    (back,) = checker.parse_buffer(out)
    assert back.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and back.x == 1.0


def test_unsigned_forged_and_replayed_frames_are_dropped_and_counted(key: SigningKey) -> None:
    ground = Codec(signing=key)
    vehicle = _pymavlink_signer(key.secret)
    good = vehicle.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0, 0, 0).pack(vehicle)
    assert len(ground.parse_datagram(good)) == 1
    assert ground.parse_datagram(good) == []  # the same timestamp again: a replay
    plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    assert ground.parse_datagram(plain.local_position_ned_encode(1, 9, 9, 9, 0, 0, 0).pack(plain)) == []
    assert ground.parse(plain.heartbeat_encode(2, 12, 0, 0, 4).pack(plain)) == []
    # RADIO_STATUS is the one message the spec lets through unsigned (a radio modem injects it)
    assert [m.get_type() for m in ground.parse(plain.radio_status_encode(1, 2, 3, 4, 5, 6, 7).pack(plain))] \
        == ["RADIO_STATUS"]
    forger = _pymavlink_signer(os.urandom(32))
    forged = forger.local_position_ned_encode(2000, 50.0, 50.0, -3.0, 0, 0, 0).pack(forger)
    assert ground.parse_datagram(forged) == []
    # an old recording: signed with the right key but more than a minute behind, on a new stream
    old = _pymavlink_signer(key.secret, link_id=9)
    old.signing.timestamp = now_ticks() - 120 * 100_000
    assert ground.parse_datagram(old.local_position_ned_encode(1, 0, 0, 0, 0, 0, 0).pack(old)) == []
    s = ground.stats
    assert (s.replayed, s.unsigned, s.bad_signature) == (2, 2, 1)


def test_a_forged_far_future_timestamp_cannot_lock_out_the_real_stream(key: SigningKey) -> None:
    ground = Codec(signing=key)
    forger = _pymavlink_signer(os.urandom(32))
    forger.signing.timestamp = now_ticks() + 10**12
    assert ground.parse_datagram(forger.heartbeat_encode(2, 12, 0, 0, 4).pack(forger)) == []
    vehicle = _pymavlink_signer(key.secret)
    assert len(ground.parse_datagram(vehicle.heartbeat_encode(2, 12, 0, 0, 4).pack(vehicle))) == 1


def test_timestamps_persist_beside_the_key_and_never_repeat(key: SigningKey) -> None:
    stream = key.stream(0)
    first = Codec(signing=key)  # takes the next free link id: 1
    first.heartbeat_gcs()
    stream.last = now_ticks() + 10**9  # as if the wall clock had stepped back by ~3 hours since
    key.save()
    assert key.path is not None and key.state_path is not None
    assert stat.S_IMODE(key.state_path.stat().st_mode) == 0o600
    again = SigningKey.from_file(key.path)
    frame = again.stream(0).sign(Codec().heartbeat_gcs())
    assert int.from_bytes(frame[-12:-6], "little") == stream.last + 1
    assert again.stream(1).last == key.stream(1).last > 0  # the codec's stream (link id 1) too
