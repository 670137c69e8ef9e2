"""A page opened in headless Chromium (Debian's, as scripts/system-deps.sh installs it), for the
tests of report.html: what the page logged to its console, its DOM once its scripts ran, and a
screenshot. WebGL runs on SwiftShader, Chromium's software renderer: there is no GPU."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--enable-logging=stderr", "--v=0",
    "--window-size=1200,900", "--virtual-time-budget=8000",
)  # fmt: skip
_CONSOLE = re.compile(r":CONSOLE:\d+\] \"(.*)\", source: ")


@dataclass(frozen=True)
class OpenedPage:
    """The console messages, the DOM after the scripts ran, and the screenshot (H, W, 3)."""

    console: tuple[str, ...]
    dom: str
    screenshot: np.ndarray


def chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        raise AssertionError("no chromium: scripts/system-deps.sh installs Debian's, as root")
    return found


def open_page(page: Path) -> OpenedPage:
    """Open ``page`` twice, for its DOM and console and for a screenshot."""
    import cv2

    with tempfile.TemporaryDirectory() as profile:
        url = page.resolve().as_uri()
        run = subprocess.run(
            [chromium(), *_FLAGS, f"--user-data-dir={profile}/a", "--dump-dom", url],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        shot = Path(profile) / "shot.png"
        subprocess.run(
            [chromium(), *_FLAGS, f"--user-data-dir={profile}/b", f"--screenshot={shot}", url],
            capture_output=True, timeout=120, check=True,
        )  # fmt: skip
        image = cv2.imread(str(shot))
    console = tuple(m.group(1) for m in _CONSOLE.finditer(run.stderr))
    return OpenedPage(console, run.stdout, image[:, :, ::-1])
