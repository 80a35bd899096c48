"""How close a failed trial's intents came to the stains it left (``scp_wbc.eval.aim``)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from scp_wbc.eval.aim import aimed_points, contact_gap, intent_gap
from scp_wbc.sim.surfaces import PlaneSurface


def _board() -> PlaneSurface:
    pose = np.eye(4)
    pose[:3, 3] = [0.6, 0.0, 0.2]
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # local x = world y
    return PlaneSurface((0.3, 0.5), pose)


def _log(cells, segments=(), ref=None):
    return SimpleNamespace(meta={"cells_left_xy": cells, "segments": list(segments)}, ref_pos=ref)


def test_gap_is_the_chart_distance_from_the_cells_left_to_the_nearest_intent():
    s = _board()
    # intents 3 cm above the board along local y = 0 ... 0.1; a cell left at local (0.08, 0.05)
    local = np.stack([np.zeros(21), np.linspace(0.0, 0.1, 21), np.full(21, 0.03)], axis=1)
    seg = {"intents": s.to_world(local).tolist()}
    gap = intent_gap(_log([[0.08, 0.05], [0.1, -0.2]], [seg, {"t_active": 1.0}]), s)
    assert gap == pytest.approx(0.08, abs=1e-6)  # height above the board does not count
    # the intents are taken over the reference when both are there
    far = s.to_world(np.array([[0.08, 0.05, 0.0]]))
    assert intent_gap(_log([[0.08, 0.05]], [seg], ref=far), s) == pytest.approx(0.08, abs=1e-6)


def test_the_reference_stands_in_for_logs_without_intents_and_nothing_left_is_none():
    s = _board()
    ref = s.to_world(np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]]))
    assert intent_gap(_log([[0.05, 0.04]], ref=ref), s) == pytest.approx(0.05, abs=1e-6)
    assert np.allclose(aimed_points(_log([], ref=ref)), ref)
    assert intent_gap(_log([], ref=ref), s) is None  # a clean board
    assert intent_gap(_log([[0.05, 0.04]]), s) is None  # no intents, no reference
    assert intent_gap(SimpleNamespace(meta={}, ref_pos=ref), s) is None  # a log from before cells were kept


def test_contact_gap_counts_only_where_the_tool_touched():
    s = _board()
    tool = s.to_world(np.array([[0.0, 0.0, 0.0], [0.07, 0.05, 0.0], [0.1, 0.0, 0.0]]))
    log = SimpleNamespace(meta={"cells_left_xy": [[0.08, 0.05]]}, tool_pos=tool,
                          in_contact=np.array([True, False, True]))
    assert contact_gap(log, s) == pytest.approx(np.hypot(0.02, 0.05), abs=1e-6)  # the hover at 1 cm is not a pass
    log.in_contact[:] = False
    assert contact_gap(log, s) is None


def test_the_log_keeps_where_the_stains_were_left_and_which_had_some_of_their_passes():
    from scp_wbc.eval.runner import stains_left
    from scp_wbc.sim.stains import StainField, StainShape

    once = StainShape(kind="blob", points=[(-0.05, 0.0)], radii=(0.01, 0.01), passes=1)
    twice = StainShape(kind="blob", points=[(0.05, 0.0)], radii=(0.01, 0.01), passes=2)
    st = StainField([once, twice], (0.3, 0.5), 0.005)
    n_once = int((st.initial & (st.initial_need == 1)).sum())
    n_twice = int((st.initial & (st.initial_need == 2)).sum())
    # one valid pass over everything: the one-pass blob goes, the two-pass one is half wiped
    st.need[st.initial] -= 1
    st.dirty &= st.need > 0
    out = stains_left(st)
    assert len(out["cells_left_xy"]) == n_twice and out["cells_left_part_wiped"] == n_twice and n_once > 0
    assert np.all(np.asarray(out["cells_left_xy"])[:, 0] > 0.03)  # the cells left are the x = +5 cm blob's
    st.reset()
    assert stains_left(st)["cells_left_part_wiped"] == 0 and len(stains_left(st)["cells_left_xy"]) == n_once + n_twice
