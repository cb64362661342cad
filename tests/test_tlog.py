"""tlog writing: pymavlink's format, append mode, flushing, and reading back a cut file."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from epsplus_agent.errors import UserError
from epsplus_agent.link import mavlink
from epsplus_agent.tlog import TlogWriter, read_tlog


def frames(n: int, signed: bool = False) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = b"k" * 32, True, 1
    out = []
    for i in range(n):
        out.append(bytes(mav.attitude_encode(i, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_pymavlink_reads_what_was_written(tmp_path):
    path = tmp_path / "a.tlog"
    with TlogWriter(path) as tlog:
        for i, frame in enumerate(frames(20)):
            tlog.write(frame, timestamp=1_700_000_000 + i * 0.1)
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := log.recv_match(type="ATTITUDE")) is not None:
        got.append((round(msg._timestamp, 3), msg.time_boot_ms))
    assert got == [(round(1_700_000_000 + i * 0.1, 3), i) for i in range(20)]


def test_append_mode_keeps_earlier_runs(tmp_path):
    path = tmp_path / "a.tlog"
    for run in range(2):
        with TlogWriter(path) as tlog:
            for frame in frames(5):
                tlog.write(frame)
    assert len(list(read_tlog(path))) == 10


@pytest.mark.parametrize("signed", [False, True])
def test_a_truncated_tlog_reads_back_up_to_the_cut(tmp_path, signed):
    path = tmp_path / "a.tlog"
    with TlogWriter(path) as tlog:
        for frame in frames(50, signed):
            tlog.write(frame)
    data = path.read_bytes()
    record = len(data) // 50
    for cut in (record * 30 + 5, record * 30 + 3, record * 30 + record - 1):  # mid-frame, mid-stamp
        cut_path = tmp_path / f"cut{cut}.tlog"
        cut_path.write_bytes(data[:cut])
        log = mavutil.mavlink_connection(str(cut_path))
        count = 0
        while log.recv_match(type="ATTITUDE") is not None:
            count += 1
        assert count == 30
        assert [m.time_boot_ms for _, m in read_tlog(cut_path)] == list(range(30))


def test_written_frames_reach_the_file_within_a_second(tmp_path):
    path = tmp_path / "a.tlog"
    tlog = TlogWriter(path, flush_interval=0.2)
    all_frames = frames(3)
    tlog.write(all_frames[0])
    time.sleep(0.25)
    tlog.write(all_frames[1])  # this write triggers the flush of both
    assert len(list(read_tlog(path))) == 2  # read by another handle while the writer is still open
    tlog.close()


def test_read_tlog_filters_types_and_missing_file(tmp_path):
    path = tmp_path / "a.tlog"
    with TlogWriter(path) as tlog:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        tlog.write(bytes(mav.heartbeat_encode(12, 3, 0, 19, 3).pack(mav)))
        tlog.write(frames(1)[0])
    assert [m.get_type() for _, m in read_tlog(path, {"HEARTBEAT"})] == ["HEARTBEAT"]
    with pytest.raises(UserError, match="does not exist"):
        list(read_tlog(tmp_path / "none.tlog"))


def test_unwritable_tlog_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="cannot write tlog"):
        TlogWriter(tmp_path / "no" / "dir" / "a.tlog")
