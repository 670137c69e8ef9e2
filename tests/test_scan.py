"""The scanning session end to end: playback cameras, the emulated board on a real pty, the
session format — re-recording the bundled session, and the lasers off on every way out."""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.cli import main
from stripescan.config.rig_config import load_rig_config
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
from stripescan.drivers.emulator.board_emulator import BoardEmulator
from stripescan.drivers.session import SessionReader
from stripescan.utils.fault_points import KILL_AT
from stripescan.utils.validation import FieldError
from tests.conftest import ROOT, SESSIONS

FIXTURE = SESSIONS / "fig10"
PLAYBACK_RIG = ROOT / "fixtures" / "rigs" / "fig10-playback.yaml"
SWEEP_MASKS = [1, 0, 2, 0, 4, 0]  # lasers 0, 1, 2 in turn, each switched off after its frames


def rig_file(
    tmp_path: Path,
    source: Path = FIXTURE,
    board: dict | None = None,
    images: str | None = None,
    **sweep,
) -> Path:
    """The playback rig file with absolute paths, playing ``source``, with ``sweep`` settings,
    ``board`` options and the sessions' ``images``."""
    data = yaml.safe_load(PLAYBACK_RIG.read_text())
    if images is not None:
        data["images"] = images
    data["calibration"] = str(FIXTURE / "calibration" / "rig.yaml")
    for camera in data["cameras"]:
        camera["session"] = str(source)
    data["poses"]["session"] = str(source)
    data["sweep"].update(sweep)
    data["board"].update(board or {})
    path = tmp_path / f"rig-{len(list(tmp_path.glob('rig-*')))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def partial_copy(rows: int, out: Path) -> Path:
    """The fixture session cut after its first ``rows`` frames (a recording that stopped)."""
    out.mkdir()
    shutil.copy(FIXTURE / "session.yaml", out)
    shutil.copytree(FIXTURE / "calibration", out / "calibration")
    lines = (FIXTURE / "frames.csv").read_text().splitlines(keepends=True)[: rows + 1]
    (out / "frames.csv").write_text("".join(lines))
    for line in lines[1:]:
        file = line.strip().rsplit(",", 1)[1]
        (out / file).parent.mkdir(exist_ok=True)
        shutil.copy(FIXTURE / file, out / file)
    info = yaml.safe_load((out / "session.yaml").read_text())
    info["status"], info["counts"] = "aborted", {"frames": rows}
    (out / "session.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    return out


def assert_same_frames(session: Path, frames: int) -> SessionReader:
    """``session`` holds the fixture's first ``frames`` frames: rows and image bytes."""
    recorded, original = SessionReader(session), SessionReader(FIXTURE)
    assert recorded.frames == original.frames[:frames]
    for frame in recorded.frames:
        assert (session / frame.file).read_bytes() == (FIXTURE / frame.file).read_bytes()
    return recorded


def command_masks(emulator: BoardEmulator) -> list[int]:
    """The laser masks the host set, in order, with repeats of the same mask folded."""
    masks: list[int] = []
    for event in emulator.events():
        if event.reason == "command" and (not masks or masks[-1] != event.mask):
            masks.append(event.mask)
    return masks


def wait_until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


def start_scan(
    rig: Path, board: str, out: Path, *extra: str, kill_at: str | None = None
) -> subprocess.Popen:
    """``stripescan scan`` in its own process, as a user would run it; ``kill_at`` names the
    point (``stripescan.utils.fault_points``) where it is to die by SIGKILL."""
    command = [sys.executable, "-m", "stripescan.cli", "scan", "--rig", str(rig)]
    command += ["--board", board, "--out", str(out), "--quiet", *extra]
    env = os.environ if kill_at is None else {**os.environ, KILL_AT: kill_at}
    return subprocess.Popen(
        command, stderr=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=_default_sigint, env=env
    )


def _default_sigint() -> None:
    # A test run started in the background inherits SIGINT ignored, and Python then installs
    # no KeyboardInterrupt handler; a user's terminal gives the scan the default, as here.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_replaying_the_fixture_re_records_it_byte_for_byte(tmp_path, capsys):
    out = tmp_path / "again"
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig_file(tmp_path)), "--board", emulator.device,
                       "--out", str(out), "--quiet"])  # fmt: skip
        assert status == 0, capsys.readouterr().err
        assert emulator.mask == 0
        masks = command_masks(emulator)
    recorded = assert_same_frames(out, 184)
    assert recorded.complete and recorded.rig_name == "sim-rig"
    assert masks == [0] * (masks[:1] == [0]) + SWEEP_MASKS * 23
    assert "recorded 184 frames" in capsys.readouterr().out


def test_horus_dialect_and_a_fixed_pose(tmp_path):
    rig = yaml.safe_load(rig_file(tmp_path).read_text())
    rig["board"] = {"dialect": "horus"}
    pose = {"position_mm": [400.0, 250.0, 1100.0], "rotation_deg": [180.0, 0.0, 0.0]}
    rig["poses"] = {"source": "fixed", "pose": pose}
    (tmp_path / "horus.yaml").write_text(yaml.safe_dump(rig))
    out = tmp_path / "s"
    with BoardEmulator(dialect="horus") as emulator:
        status = main(["scan", "--rig", str(tmp_path / "horus.yaml"), "--board",
                       emulator.device, "--out", str(out), "--sweeps", "2", "--quiet"])  # fmt: skip
        assert status == 0
        commands = emulator.commands()
    assert {"M71T1", "M71T2", "M71T3", "M70T1", "M70T2", "M70T3"} <= set(commands)
    session = SessionReader(out)
    assert len(session) == 16 and {f.pose[:3] for f in session} == {(400.0, 250.0, 1100.0)}


def test_an_exception_mid_sweep_leaves_lasers_off_and_frames_intact(tmp_path, capsys):
    # The recording stops after laser 0 of sweep 2: asking for a third sweep runs out of
    # images while laser 1 is on.
    source = partial_copy(20, tmp_path / "cut")
    out = tmp_path / "s"
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig_file(tmp_path, source)), "--board",
                       emulator.device, "--out", str(out), "--sweeps", "3", "--quiet"])  # fmt: skip
        assert emulator.mask == 0 and command_masks(emulator)[-2:] == [2, 0]
    assert status == 1
    err = capsys.readouterr().err
    assert "the board acknowledged the lasers off" in err and f"{out} keeps 20 frames" in err
    session = assert_same_frames(out, 20)
    assert session.status == "aborted"


@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 143)]
)
@pytest.mark.parametrize(
    "again_after_s", [None, 0.001, 0.05], ids=["once", "twice 1 ms", "twice 50 ms"]
)
def test_ctrl_c_sigterm_and_sighup_switch_the_laser_off_and_abort(
    tmp_path, sig, code, again_after_s
):
    """A stop while laser 1 is on, and perhaps the same signal again ``again_after_s`` later,
    while the lasers are being switched off and the session closed: that one is ignored."""
    out = tmp_path / "s"
    with BoardEmulator() as emulator:
        rig = rig_file(tmp_path, board={"max_on_ms": 5000}, settle_ms=400)
        scan = start_scan(rig, emulator.device, out)
        wait_until(lambda: emulator.mask == 0b010, 30, "laser 1 to be on")
        scan.send_signal(sig)
        if again_after_s is not None:
            time.sleep(again_after_s)
            scan.send_signal(sig)
        _, err = scan.communicate(timeout=30)
        assert scan.returncode == code, err
        assert "Traceback" not in err
        off = emulator.events()[-1]
    assert off.mask == 0 and off.reason == "command", "the host, not the watchdog, switched off"
    session = assert_same_frames(out, 4)
    assert session.status == "aborted"
    assert "the board acknowledged the lasers off" in err


def test_sigkill_with_a_laser_on_is_caught_by_the_watchdog_and_the_scan_resumes(tmp_path):
    out = tmp_path / "s"
    watchdog_ms = 300  # the host sets the board's period from the rig file
    rig = rig_file(tmp_path, board={"watchdog_ms": watchdog_ms, "max_on_ms": 5000}, settle_ms=400)
    with BoardEmulator() as emulator:
        scan = start_scan(rig, emulator.device, out)
        wait_until(lambda: emulator.mask == 0b100, 30, "laser 2 to be on")
        killed = time.monotonic()
        scan.kill()
        scan.wait(timeout=10)
        wait_until(lambda: emulator.mask == 0, 5, "the watchdog")
        off = emulator.events()[-1]
        assert off.reason == "watchdog"
        # The watchdog counts from the last command, which came before the kill.
        assert off.t_s - killed < watchdog_ms / 1000 + 0.15

        session = SessionReader(out)
        assert session.status == "recording" and len(session) == 6

        resumed = start_scan(rig_file(tmp_path), emulator.device, out, "--resume")
        _, err = resumed.communicate(timeout=60)
        assert resumed.returncode == 0, err
    final = assert_same_frames(out, 184)
    assert final.complete and len(final.info["resumed"]) == 1


def test_the_line_hanging_up_mid_sweep_is_a_clear_error_and_the_session_is_kept(tmp_path, capsys):
    out = tmp_path / "s"
    with BoardEmulator() as emulator:

        def hang_up_when_laser_1_is_on() -> None:
            wait_until(lambda: emulator.mask == 0b010, 30, "laser 1 to be on")
            emulator.hang_up()

        thread = threading.Thread(target=hang_up_when_laser_1_is_on, daemon=True)
        thread.start()
        status = main(["scan", "--rig", str(rig_file(tmp_path, settle_ms=200)), "--board",
                       emulator.device, "--out", str(out), "--quiet"])  # fmt: skip
        thread.join(timeout=5)
        assert emulator.mask == 0 and emulator.events()[-1].reason == "hangup"
    assert status == 1
    err = capsys.readouterr().err
    assert emulator.device in err and f"{out} keeps 4 frames" in err
    # The line is gone: the host cannot know the lasers are off, and says so.
    assert "the board did not acknowledge the lasers off: its watchdog" in err
    assert assert_same_frames(out, 4).status == "aborted"


def test_resume_refuses_a_session_of_another_rig(tmp_path, capsys):
    source = partial_copy(4, tmp_path / "cut")
    info = yaml.safe_load((source / "session.yaml").read_text())
    info["rig"]["name"] = "other-rig"
    (source / "session.yaml").write_text(yaml.safe_dump(info))
    before = (source / "frames.csv").read_bytes()
    status = main(["scan", "--rig", str(rig_file(tmp_path)), "--board", "/dev/null",
                   "--out", str(source), "--resume"])  # fmt: skip
    assert status == 2
    assert "rig.name: expected 'sim-rig', found 'other-rig'" in capsys.readouterr().err
    assert (source / "frames.csv").read_bytes() == before


def test_a_rig_storing_netpbm_records_the_same_pixels_as_pgm_and_resumes_only_so(tmp_path, capsys):
    out = tmp_path / "netpbm"
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig_file(tmp_path, images="netpbm")), "--board",
                       emulator.device, "--out", str(out), "--sweeps", "2", "--quiet"])  # fmt: skip
        assert status == 0, capsys.readouterr().err
    recorded, original = SessionReader(out), SessionReader(FIXTURE)
    assert recorded.images == "netpbm" and recorded.info["format_version"] == 5
    assert len(recorded) == 16
    for mine, theirs in zip(recorded.frames, original.frames, strict=False):
        assert mine.file == theirs.file.replace(".png", ".pgm")
        np.testing.assert_array_equal(recorded.read_image(mine), original.read_image(theirs))
    cut = partial_copy(4, tmp_path / "cut")
    status = main(["scan", "--rig", str(rig_file(tmp_path, images="netpbm")), "--board",
                   "/dev/null", "--out", str(cut), "--resume"])  # fmt: skip
    assert status == 2
    assert "images: expected 'netpbm', as the rig file stores images, found 'png'" in (
        capsys.readouterr().err
    )


def test_emulate_board_prints_a_device_a_driver_can_use():
    board_process = subprocess.Popen(
        [sys.executable, "-m", "stripescan.cli", "emulate-board", "--quiet"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        device = board_process.stdout.readline().strip()
        assert os.path.exists(device), device
        with BOARD_DIALECTS.make("stripescan", device) as board:
            board.arm()
            assert board.set_laser(1) == 0b010
            assert board.status().mask == 0b010
    finally:
        board_process.terminate()
        board_process.wait(timeout=10)
    assert board_process.returncode == 0


def test_devices_says_what_it_found(capsys):
    assert main(["devices"]) == 0
    out = capsys.readouterr().out.lower()
    assert "camera" in out or "v4l2" in out
    assert "serial" in out


def test_a_rig_that_cannot_start_leaves_nothing_behind(tmp_path, capsys):
    out = tmp_path / "s"
    status = main(["scan", "--rig", str(rig_file(tmp_path)), "--board",
                   str(tmp_path / "no-such-tty"), "--out", str(out), "--quiet"])  # fmt: skip
    assert status == 1
    err = capsys.readouterr().err
    assert "no-such-tty" in err and "no session was recorded" in err
    assert "no laser was switched on" in err
    assert not out.exists()


def test_a_scan_killed_while_it_creates_the_session_leaves_nothing_to_clear(tmp_path, capsys):
    """SIGKILL with frames.csv, the folders, the calibration and session.yaml staged but not
    yet in place: no half-made session at --out, and a plain scan there then works and removes
    the staging folder."""
    out = tmp_path / "s"
    rig = rig_file(tmp_path)
    with BoardEmulator() as emulator:
        killed = start_scan(rig, emulator.device, out, "--sweeps", "1", kill_at="session-staged")
        _, err = killed.communicate(timeout=60)
        assert killed.returncode == -signal.SIGKILL, err
        assert not out.exists()
        assert [p.name.split(".")[1] for p in tmp_path.glob(".s.*")] == ["s"]
        status = main(["scan", "--rig", str(rig), "--board", emulator.device, "--out", str(out),
                       "--sweeps", "1", "--quiet"])  # fmt: skip
        assert status == 0, capsys.readouterr().err
    assert list(tmp_path.glob(".s.*")) == []
    assert assert_same_frames(out, 8).complete
    assert main(["info", str(out)]) == 0
    assert "calibration: rig 'sim-rig'" in capsys.readouterr().out


def test_a_session_without_its_calibration_is_not_complete_until_resumed(tmp_path, capsys):
    """A session cut off before its calibration was written (as one made before creation was
    atomic could be): info says so and exits 1; --resume writes it."""
    out = partial_copy(4, tmp_path / "cut")
    shutil.rmtree(out / "calibration")
    (out / "calibration").mkdir()
    assert main(["info", str(out)]) == 1
    assert "calibration: unusable" in capsys.readouterr().out
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig_file(tmp_path)), "--board", emulator.device,
                       "--out", str(out), "--resume", "--quiet"])  # fmt: skip
        assert status == 0, capsys.readouterr().err
    assert main(["info", str(out)]) == 0
    written = load_rig_calibration(out / "calibration" / "rig.yaml")
    recorded = load_rig_calibration(FIXTURE / "calibration" / "rig.yaml")
    np.testing.assert_allclose(written.T_flange_sensor, recorded.T_flange_sensor, atol=1e-12)
    assert [laser.offset_mm for laser in written.lasers] == [
        laser.offset_mm for laser in recorded.lasers
    ]


def test_a_calibration_without_a_laser_the_session_uses_is_a_clear_error(tmp_path, capsys):
    out = partial_copy(8, tmp_path / "cut")
    rig = yaml.safe_load((out / "calibration" / "rig.yaml").read_text())
    rig["lasers"] = [laser for laser in rig["lasers"] if laser["id"] != 2]
    (out / "calibration" / "rig.yaml").write_text(yaml.safe_dump(rig))
    assert main(["info", str(out)]) == 1
    assert "a plane for laser 2" in capsys.readouterr().out
    assert main(["triangulate", str(out), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "rig.yaml" in err and "lasers" in err and "laser 2" in err


def test_a_laser_the_board_switched_off_labels_no_frame(tmp_path, capsys):
    """A settle of 99 ms against a maximum on-time of 100 ms: the board switches laser 0 off
    before its frames are retrieved; the scan stops as a board fault and writes no frame as a
    laser frame."""
    out = tmp_path / "s"
    rig = rig_file(tmp_path, board={"max_on_ms": 100}, settle_ms=99)
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig), "--board", emulator.device, "--out", str(out),
                       "--sweeps", "1", "--quiet"])  # fmt: skip
        assert "max-on" in [event.reason for event in emulator.events()]
    assert status == 1
    assert "laser 0 was not on when the frames had been taken" in capsys.readouterr().err
    assert [frame.laser for frame in SessionReader(out)] == [-1, -1]


def test_a_settle_as_long_as_the_maximum_on_time_is_refused(tmp_path):
    rig = rig_file(tmp_path, board={"max_on_ms": 300}, settle_ms=300)
    with pytest.raises(
        FieldError, match="'sweep.settle_ms': expected less than the board's max_on_ms"
    ):
        load_rig_config(rig)
    # The dialect's default maximum on-time (2000 ms) counts when the rig file sets none.
    with pytest.raises(FieldError, match="max_on_ms \\(2000 ms\\)"):
        load_rig_config(rig_file(tmp_path, settle_ms=2500))


def _file_size_limit(limit_bytes: int):
    """A preexec_fn: files of at most ``limit_bytes`` (writes beyond fail with EFBIG, as on a
    disk without room), with SIGINT at its default."""

    def limit() -> None:
        _default_sigint()
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of death
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return limit


def test_a_disk_that_cannot_take_a_frame_aborts_the_session_for_a_resume(tmp_path):
    """No frame image fits under a 40 kB file-size limit (a real OS limit, not a mock): the
    scan stops as a device fault, with one clear message, the lasers off and the session
    aborted; a resume once there is room completes it."""
    out = tmp_path / "s"
    rig = rig_file(tmp_path)
    with BoardEmulator() as emulator:
        command = [sys.executable, "-m", "stripescan.cli", "scan", "--rig", str(rig),
                   "--board", emulator.device, "--out", str(out), "--quiet"]  # fmt: skip
        full = subprocess.run(
            command, capture_output=True, text=True, cwd=ROOT,
            preexec_fn=_file_size_limit(40_000),
        )  # fmt: skip
        assert full.returncode == 1, full.stderr
        assert "Traceback" not in full.stderr
        assert "the session cannot be written" in full.stderr and "File too large" in full.stderr
        assert f"{out} keeps 0 frames (complete it with --resume)" in full.stderr
        assert emulator.mask == 0
        assert SessionReader(out).status == "aborted"
        resumed = start_scan(rig, emulator.device, out, "--resume")
        _, err = resumed.communicate(timeout=60)
        assert resumed.returncode == 0, err
    assert assert_same_frames(out, 184).complete


def test_a_camera_failing_mid_scan_is_a_device_fault_with_the_resume_hint(tmp_path, capsys):
    """The playback camera's sixth frame is damaged, as a real camera's stream breaks: exit 1,
    the lasers off, the frames before it kept for --resume."""
    source = partial_copy(16, tmp_path / "cut")
    damaged = source / SessionReader(source).frames[5].file
    damaged.write_bytes(damaged.read_bytes()[:100])
    out = tmp_path / "s"
    with BoardEmulator() as emulator:
        status = main(["scan", "--rig", str(rig_file(tmp_path, source)), "--board",
                       emulator.device, "--out", str(out), "--sweeps", "2", "--quiet"])  # fmt: skip
        assert emulator.mask == 0
    err = capsys.readouterr().err
    assert status == 1, err
    assert "playback camera" in err and str(damaged) in err
    assert f"{out} keeps 4 frames (complete it with --resume)" in err


@pytest.mark.parametrize("delay_s", [0.0, 0.3, 0.6, 1.0])
def test_emulate_board_stops_cleanly_at_any_instant(delay_s):
    """SIGTERM at chosen moments of its start (imports, the pty, the first line) and a second
    right after: exit 0, no traceback."""
    board_process = subprocess.Popen(
        [sys.executable, "-m", "stripescan.cli", "emulate-board", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    time.sleep(delay_s)
    board_process.terminate()
    time.sleep(0.001)
    board_process.terminate()
    _, err = board_process.communicate(timeout=30)
    assert "Traceback" not in err
    # Before Python sets its handlers SIGTERM has its default action: the process just ends.
    assert board_process.returncode in (0, -signal.SIGTERM), err
