"""``rlsar doctor`` on the emulator and the sim reader, and its phase measurements on known scans."""


import numpy as np
import pytest

from rlsar.cli import main
from rlsar.config import load_settings
from rlsar.devices.doctor import Report, analyse_scan, scan_line
from rlsar.records import Feedback, Reads, ScanLog, Scene, SceneTag
from rlsar.sim.scanner import SimScanner

TAG = Scene((SceneTag("E200001", 1.43, 1.07, 0.6),))  # off the grid, near the track's middle line


def _line_scan(config, seed=0, flip=False):
    """A straight scan along the doctor's line at the configured speed, as the sim reader reads it."""
    settings = load_settings(config)
    (_, start), (_, end) = [(m.x, (m.x, m.y)) for m in scan_line(settings)]
    duration = 60.0 * (end[0] - start[0]) * 1000.0 / settings.track.speed_mm_min
    t = np.linspace(0.0, duration, int(duration * 10) + 1)
    xy = np.column_stack([np.linspace(start[0], end[0], t.size), np.full(t.size, start[1])])
    reads = SimScanner(TAG, settings, rng=np.random.default_rng(seed)).reads_on_path(t, xy)
    if flip:  # a reader whose phase falls with distance
        period = settings.radio.phase_period_rad
        reads = Reads.from_columns(reads.t, reads.epc, reads.rssi_dbm,
                                   np.mod(-reads.phase_rad, period), reads.frequency_hz)
    return ScanLog(Feedback.from_columns(t, xy[:, 0], xy[:, 1]), reads)


@pytest.mark.parametrize("flip, sign", [(False, 1), (True, -1)])
def test_the_phase_sign_is_measured_from_the_scan(flip, sign):
    report = Report()
    analyse_scan(_line_scan("thesis", flip=flip), report)
    assert report.ready, report.lines
    assert report.config["reader"] == {"phase_sign": sign}
    assert report.config["radio"]["phase_range"] == "pi"
    assert any("tag 1.8" in line for line in report.lines)  # 1.8 m below the antenna plane


def test_a_hopping_reader_with_channel_offsets_is_told_to_combine_channels():
    report = Report()
    analyse_scan(_line_scan("realistic"), report)
    assert report.ready, report.lines
    assert report.config["sar"] == {"combine": "channels"}
    assert report.config["reader"] == {"phase_sign": 1}  # a real-time scan revisits each channel


def test_a_scan_without_reads_is_a_problem():
    report = Report()
    empty = ScanLog(Feedback.from_columns([0.0, 1.0], [0.0, 1.0], [0.0, 0.0]), Reads.empty())
    analyse_scan(empty, report)
    assert not report.ready and "read no tag" in report.lines[0]


@pytest.mark.slow  # a 1 m scan on the emulator
def test_doctor_scans_on_the_emulator_and_prints_the_config_lines(tmp_path, capsys):
    (tmp_path / "scene.json").write_text(
        '{"tags": [{"epc": "E200001", "x": 1.43, "y": 1.07, "z": 0.6}]}')
    rc = main(["doctor", "--track", "emulator?scale=10", "--reader", "sim", "--config", "thesis",
               "--scene", str(tmp_path / "scene.json"), "--scan"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "phase_sign = 1" in out and 'phase_range = "pi"' in out and "rig ready" in out


def test_doctor_names_a_track_bound_beyond_grbls_travel_and_exits_2(tmp_path, capsys):
    (tmp_path / "wide.toml").write_text("[track]\nx = [0.0, 3.5]\n")
    rc = main(["doctor", "--track", "emulator", "--reader", "sim",
               "--config", str(tmp_path / "wide.toml")])
    captured = capsys.readouterr()
    assert rc == 2
    assert "PROBLEM  track.x [0, 3.5] m" in captured.out and "$130=3000.000" in captured.out
    assert captured.err == "rlsar: error: rig not ready: 1 problem(s)\n"


def test_the_scan_prints_the_channel_offsets_as_config_lines():
    report = Report()
    analyse_scan(_line_scan("realistic"), report)
    lines = {line.split("=")[0].strip(): line.split("=", 1)[1] for line in report.lines
             if "[reader] channel" in line}
    khz = [float(v) for v in lines["[reader] channels_khz"].strip(" []").split(",")]
    printed = np.array([float(v) for v in lines["[reader] channel_offsets_rad"].strip(" []").split(",")])
    assert len(khz) == printed.size > 10
    true = SimScanner(TAG, load_settings("realistic"), rng=np.random.default_rng(0))._channel_offset
    from rlsar.sim.radio import FCC_CHANNELS_HZ

    index = [int(np.argmin(np.abs(FCC_CHANNELS_HZ / 1e3 - k))) for k in khz]
    expected = true[index] - true[index[0]]
    error = np.angle(np.exp(2j * (printed - expected))) / 2  # π-ambiguous: offsets modulo π
    # the floor bounce's phase changes across the band too: a single tag's table is good to ~0.1 rad
    assert np.sqrt(np.mean(error**2)) < 0.15 and np.abs(error).max() < 0.35, error


def test_doctor_with_the_track_alone_checks_the_track(capsys):
    from rlsar.cli import main

    assert main(["doctor", "--track", "emulator?scale=10"]) == 0
    out = capsys.readouterr().out
    assert "state Idle" in out and "reader:" not in out and out.strip().endswith(
        "track ready (no reader checked)")
    assert main(["doctor", "--track", "emulator?scale=10", "--scan"]) == 2
    assert "--scan needs --reader" in capsys.readouterr().err


def test_a_track_longer_than_the_travel_is_told_the_setting_to_send():
    from rlsar.config import TrackConfig
    from rlsar.devices.grbl_board import BoardSettings

    board = BoardSettings({"$130": "3000.000", "$131": "2000.000"})
    (problem,) = board.problems(TrackConfig(x=(0.0, 3.5)))
    assert "send $130=3500 (the track's 3.5 m) or more" in problem, problem
