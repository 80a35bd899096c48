"""Headless Chromium for the Meshcat browser tests (installed with apt-get when missing)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
WINDOW = (800, 600)


def _find_chromium() -> str | None:
    for name in ("/usr/bin/chromium", "chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="session")
def chromium() -> str:
    """Path of the chromium binary; installs Debian's ``chromium`` package if it is missing."""
    path = _find_chromium()
    if path:
        return path
    log = []
    try:
        for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=900,
                                 env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
            log.append(f"{' '.join(cmd)} -> exit {res.returncode}: {res.stderr.strip()[-300:]}")
            if res.returncode != 0:
                break
    except (OSError, subprocess.SubprocessError) as exc:
        log.append(f"{type(exc).__name__}: {exc}")
    path = _find_chromium()
    if not path:
        pytest.skip("browser test needs chromium, which is missing and could not be installed with "
                    "'apt-get install -y chromium': " + " | ".join(log))
    return path


def _run_chromium(cmd: list[str], timeout_s: float) -> subprocess.CompletedProcess | None:
    """Run chromium in its own process group; on a timeout kill the whole group (renderer and GPU
    processes included) and return None."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def screenshot(chromium: str, url: str, tmp_path: Path, name: str, budget_ms: int = 4000,
               attempts: int = 3, timeout_s: float = 60.0) -> np.ndarray:
    """Load ``url`` in headless Chromium (800x600) and return the screenshot as (H, W, 3) uint8.

    Headless Chromium now and then never ends its virtual-time budget on a page that animates;
    such a run is killed after ``timeout_s`` and tried again with a fresh profile, up to
    ``attempts`` times."""
    from PIL import Image

    png = tmp_path / f"{name}.png"
    tries = []
    for attempt in range(attempts):
        profile = tmp_path / f"profile-{name}-{attempt}"
        cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}",
               f"--window-size={WINDOW[0]},{WINDOW[1]}", f"--virtual-time-budget={budget_ms}", url]
        png.unlink(missing_ok=True)
        res = _run_chromium(cmd, timeout_s)
        if res is not None and png.is_file():
            return np.asarray(Image.open(png).convert("RGB"))
        tries.append(f"timed out after {timeout_s:g} s" if res is None
                     else f"exit {res.returncode}: {res.stderr[-600:]}")
    raise AssertionError(f"chromium wrote no screenshot of {url} in {attempts} attempts: " + " | ".join(tries))


def project(points: np.ndarray, eye: np.ndarray, target: np.ndarray, fov_deg: float = 75.0,
            size: tuple[int, int] = WINDOW) -> np.ndarray:
    """Pixel (column, row) of world points for meshcat's default perspective camera at ``eye``
    looking at ``target`` with world z up."""
    pts = np.asarray(points, float).reshape(-1, 3)
    f = target - eye
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = pts - eye
    x, y, z = d @ r, d @ u, d @ f
    t = np.tan(np.radians(fov_deg) / 2)
    w, h = size
    ndc_x = x / (z * t * (w / h))
    ndc_y = y / (z * t)
    return np.stack([(ndc_x + 1) / 2 * w, (1 - ndc_y) / 2 * h], axis=1)
