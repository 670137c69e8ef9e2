"""The replay's output folder: whole or not at all, and never over another session's results."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

import pytest
import yaml

from stripescan.utils.fault_points import KILL_AT
from stripescan.utils.staged_folders import remove_stale
from stripescan.workflows.output_folder import (
    REPORT_YAML,
    OutputConflict,
    session_fingerprint,
    staged_output,
)
from tests.conftest import ROOT, SESSIONS


def _results(folder, fingerprint, text="results"):
    (folder / REPORT_YAML).write_text(yaml.safe_dump({"session": {"fingerprint": fingerprint}}))
    (folder / "model-250.ply").write_text(text)


def test_a_copy_of_a_session_has_its_fingerprint_and_another_session_not(tmp_path):
    copy = tmp_path / "fig10"
    shutil.copytree(SESSIONS / "fig10", copy, ignore=shutil.ignore_patterns("cam*"))
    assert session_fingerprint(copy) == session_fingerprint(SESSIONS / "fig10")
    assert session_fingerprint(SESSIONS / "calibration") != session_fingerprint(copy)


def test_results_appear_only_when_whole(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), staged_output(out, "abc") as staging:
        _results(staging, "abc")
        assert not out.exists()
        raise RuntimeError("the modelling stage failed")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with staged_output(out, "abc") as staging:
        _results(staging, "abc")
    assert (out / "model-250.ply").read_text() == "results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_the_same_sessions_results_are_replaced_and_a_failure_keeps_them(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _results(out, "abc", "first")
    with pytest.raises(KeyboardInterrupt), staged_output(out, "abc") as staging:
        _results(staging, "abc", "second")
        raise KeyboardInterrupt
    assert (out / "model-250.ply").read_text() == "first"
    with staged_output(out, "abc") as staging:
        _results(staging, "abc", "second")
    assert (out / "model-250.ply").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("held", ["other", None])
def test_another_sessions_or_foreign_files_are_refused_untouched(tmp_path, held):
    out = tmp_path / "out"
    out.mkdir()
    if held is None:
        (out / "notes.txt").write_text("mine")
    else:
        _results(out, held)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    match = "another session" if held else "holds no stripescan report.yaml"
    with pytest.raises(OutputConflict, match=match), staged_output(out, "abc"):
        pytest.fail("the block must not run")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_empty_folder_is_used(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with staged_output(out, "abc") as staging:
        _results(staging, "abc")
    assert (out / REPORT_YAML).is_file()


_REPLACE_IN_A_CHILD = """
import sys
from pathlib import Path
import yaml
from stripescan.utils import staged_folders
from stripescan.workflows.output_folder import REPORT_YAML, staged_output

if sys.argv[2] == "no-exchange":  # a file system that cannot swap two folders
    def refuse(a, b):
        raise OSError("no RENAME_EXCHANGE here")
    staged_folders._exchange = refuse
with staged_output(Path(sys.argv[1]), "abc") as staging:
    (staging / REPORT_YAML).write_text(yaml.safe_dump({"session": {"fingerprint": "abc"}}))
    (staging / "model-250.ply").write_text("second")
"""


@pytest.mark.parametrize(
    ("point", "exchange", "after_kill"),
    [("folder-swapped", "exchange", "second"), ("folder-moved-aside", "no-exchange", None)],
)
def test_a_replay_killed_while_it_puts_its_results_in_place(tmp_path, point, exchange, after_kill):
    """SIGKILL at the swap: ``out`` holds the old results or the new, never nothing, once the
    next run has started; it removes whatever the killed one left beside ``out``."""
    out = tmp_path / "out"
    out.mkdir()
    _results(out, "abc", "first")
    child = subprocess.run(
        [sys.executable, "-c", _REPLACE_IN_A_CHILD, str(out), exchange],
        env={**os.environ, KILL_AT: point},
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    leftovers = sorted(p for p in tmp_path.iterdir() if p.name != "out")
    assert all(p.name.startswith(".out.") for p in leftovers)
    if after_kill is None:
        # The old results moved aside (an .old folder), the new not yet in place (.partial).
        assert not out.exists() and len(leftovers) == 2
    else:
        assert (out / "model-250.ply").read_text() == after_kill and len(leftovers) == 1
    assert remove_stale(out) == leftovers
    assert (out / "model-250.ply").read_text() == (after_kill or "first")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
