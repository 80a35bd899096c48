"""Intents -> similarity mapping -> pose DMP: the reference stays on the true surface."""

from __future__ import annotations

import numpy as np

from scp_wbc import quaternion as Q
from scp_wbc.dmp import next_segment
from scp_wbc.mapping import SimilarityMapper

from .conftest import tool_quats


def test_mapped_segments_give_an_on_surface_reference(fitted):
    truth, model = fitted("bumps")
    mapper = SimilarityMapper(model)
    rng = np.random.default_rng(21)
    n = 40
    x = np.linspace(-0.18, 0.18, n)
    y = 0.06 * np.sin(np.linspace(0, 2 * np.pi, n))
    intents = truth.point(x, y) + rng.uniform(0.005, 0.02, (n, 1)) * truth.normal(x, y)
    ref, prev = None, None
    for k, t_sw in ((0, 0.0), (8, 0.8), (16, 1.6), (24, 2.4)):
        res = mapper.map(intents[k:k + 16], previous=prev)
        ref = next_segment(ref, t_sw, res.positions, res.quats, 1.2, blend=0.05)
        prev = res
    xs, ys, d = truth.project(ref.position)
    print(f"reference: max distance to the true surface {np.abs(d).max() * 1e3:.3f} mm over {len(ref)} samples")
    assert np.abs(d).max() < 1e-3
    # tool axis stays aligned with the surface normal (tool z = -n) within 2 deg
    tool_z = Q.rotate(ref.quat, np.array([0.0, 0.0, 1.0]))
    ang = np.degrees(np.arccos(np.clip(-np.sum(tool_z * truth.normal(xs, ys), axis=1), -1, 1)))
    assert ang.max() < 2.0
    assert Q.distance(ref.quat[0], tool_quats(truth, xs[:1], ys[:1])[0]) < np.radians(3.0)
