"""Progress on stderr: tqdm's bar on a terminal (a real pseudo-terminal here), plain lines of
the same text anywhere else."""

from __future__ import annotations

import io
import os

from stripescan.cli.progress import ProgressBar


def test_off_a_terminal_progress_is_plain_lines_at_intervals_and_at_the_end():
    stream = io.StringIO()
    progress = ProgressBar("sweeps", stream=stream, line_interval_s=3600.0)
    for done in range(1, 11):
        progress(done, 10)
    text = stream.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 2  # the first step, then nothing within the interval, then the end
    assert lines[0].startswith("sweeps:") and "1/10" in lines[0]
    assert "10/10" in lines[1] and "100%" in lines[1]


def test_on_a_terminal_progress_is_tqdms_bar_redrawn_in_place():
    controller, terminal = os.openpty()
    with open(terminal, "w", encoding="utf-8", closefd=True) as stream:
        progress = ProgressBar("frames", stream=stream)
        assert progress.terminal
        for done in range(1, 6):
            progress(done, 5)
    drawn = os.read(controller, 65536).decode("utf-8", "replace")
    os.close(controller)
    assert "\r" in drawn and "frames" in drawn and "5/5" in drawn


def test_quiet_progress_writes_nothing():
    stream = io.StringIO()
    progress = ProgressBar("models", quiet=True, stream=stream)
    progress(1, 1)
    assert stream.getvalue() == ""
