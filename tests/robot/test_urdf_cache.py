"""The engine-ready URDF copy is written safely when several loaders prepare it at once."""

from __future__ import annotations

import threading
import xml.etree.ElementTree as ET
from pathlib import Path

from scp_wbc.robot.urdf import prepare_urdf

URDF = Path(__file__).resolve().parents[2] / "robots" / "iiwa14" / "iiwa14.urdf"


def test_concurrent_preparations_of_one_urdf_all_succeed(tmp_path):
    """Eight loaders (as an evaluation's worker processes do on a fresh cache) start together:
    each gets the same complete file and no temporary file is left behind."""
    for round_ in range(5):
        cache = tmp_path / f"cache{round_}"
        barrier = threading.Barrier(8)
        out, errors = [], []

        def load() -> None:
            barrier.wait()
            try:
                out.append(prepare_urdf(URDF, cache_dir=cache))
            except Exception as exc:  # noqa: BLE001 - reported below
                errors.append(exc)

        threads = [threading.Thread(target=load) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors
        assert len(set(out)) == 1 and len(out) == 8
        assert ET.parse(out[0]).getroot().tag == "robot"
        assert sorted(p.name for p in cache.iterdir()) == [out[0].name]
        assert out[0].stat().st_mode & 0o044 == 0o044  # readable by group and others, as before
