"""Stain generation, removal only under valid contact, safety events, stroke segmentation."""

from dataclasses import dataclass

import numpy as np
import pytest

from scp_wbc.config import from_dict
from scp_wbc.sim.stains import (SafetyMonitor, StainError, StainField, StainShape, StainSpec, StrokeSegmenter,
                                contact_angles, generate_stains, rasterize)
from scp_wbc.sim.task import load_task


@dataclass
class FakeContact:
    in_contact: bool = True
    force_normal: float = 10.0
    ends_touching: tuple = (True, True)
    non_tool_contact: bool = False


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def tool_over(surface, x, y, height=0.0, tilt=0.0, yaw=0.0):
    """Tool pose over local (x, y): z = -n, x along local x turned by yaw, tilted about tool x."""
    F = np.asarray(surface.frame(x, y)).reshape(3, 3)
    cz, sz = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = F @ np.diag([1.0, -1.0, -1.0]) @ Rz @ _rx(tilt)
    T[:3, 3] = np.asarray(surface.point(x, y)).reshape(3) + height * F[:, 2]
    return T


@pytest.fixture(scope="module")
def whiteboard():
    task = load_task("whiteboard")
    return task, task.make_surface()


@pytest.fixture(scope="module")
def windscreen():
    task = load_task("windscreen")
    return task, task.make_surface()


def blob_field(surface, center=(0.0, 0.0), r=0.03):
    return StainField([StainShape("blob", [center], radii=(r, r))], surface.size, 0.005)


def test_generation_is_seeded_and_inside_the_region():
    spec = StainSpec(count=(2, 4))
    a = generate_stains(spec, (0.4, 0.5), 7)
    b = generate_stains(spec, (0.4, 0.5), 7)
    c = generate_stains(spec, (0.4, 0.5), 8)
    assert [s.to_json() for s in a] == [s.to_json() for s in b]
    assert [s.to_json() for s in a] != [s.to_json() for s in c]
    for seed in range(30):
        for s in generate_stains(spec, (0.4, 0.5), seed):
            x0, x1, y0, y1 = s.extent()
            assert x0 >= -0.2 + spec.margin - 1e-9 and x1 <= 0.2 - spec.margin + 1e-9
            assert y0 >= -0.25 + spec.margin - 1e-9 and y1 <= 0.25 - spec.margin + 1e-9


def test_rasterize_blob_area():
    mask = rasterize([StainShape("blob", [(0.0, 0.0)], radii=(0.05, 0.05))], (0.4, 0.4), 0.005)
    area = mask.sum() * 0.005 ** 2
    assert area == pytest.approx(np.pi * 0.05 ** 2, rel=0.05)


def test_spec_outside_the_surface_is_an_error():
    with pytest.raises(StainError, match="outside the surface"):
        generate_stains(StainSpec(region=(-0.1, 0.3, -0.1, 0.1)), (0.4, 0.5), 0)
    spec = StainSpec(layout=[StainShape("stroke", [(0.0, 0.0), (0.25, 0.0)], width=0.02)])
    with pytest.raises(StainError, match="layout"):
        generate_stains(spec, (0.4, 0.5), 0)
    with pytest.raises(StainError, match="margin"):
        generate_stains(StainSpec(margin=0.3), (0.4, 0.5), 0)
    with pytest.raises(StainError, match="stains.count"):
        from_dict(StainSpec, {"count": [3, 1]}, "task.yaml")
    with pytest.raises(Exception, match="stains.layout.width|width"):
        from_dict(StainSpec, {"layout": [{"kind": "stroke", "points": [[0, 0], [0.1, 0]], "width": -1.0}]}, "t.yaml")


def test_valid_sponge_contact_removes_only_the_footprint(whiteboard):
    task, surf = whiteboard
    f = StainField([StainShape("stroke", [(-0.15, 0.0), (0.15, 0.0)], width=0.02)], surf.size, 0.005)
    n0 = f.n_initial
    removed = f.update(FakeContact(), tool_over(surf, 0.0, 0.0, height=-0.003), surf, task.tool, task.contact)
    hx = task.tool.sponge.size[0] / 2
    # the sponge's x side (0.10 m) lies along the stroke: about 0.10 m of the 0.30 m trace is removed
    assert removed == pytest.approx(n0 * (2 * hx) / 0.32, rel=0.2)
    left = f.dirty_points()
    assert np.all(np.abs(left[:, 0]) > hx - 0.005)


def test_hovering_5mm_above_removes_nothing(whiteboard):
    task, surf = whiteboard
    f = blob_field(surf)
    T = tool_over(surf, 0.0, 0.0, height=0.005)
    assert f.update(FakeContact(in_contact=False, force_normal=0.0), T, surf, task.tool, task.contact) == 0
    # even if something else reported contact, the tool point is 5 mm off the true surface
    assert f.update(FakeContact(), T, surf, task.tool, task.contact) == 0
    assert f.n_remaining == f.n_initial


def test_force_outside_the_band_removes_nothing(whiteboard):
    task, surf = whiteboard
    lo, hi = task.contact.force_band
    T = tool_over(surf, 0.0, 0.0, height=-0.002)
    for force in (0.5 * lo, hi + 5.0):
        f = blob_field(surf)
        assert f.update(FakeContact(force_normal=force), T, surf, task.tool, task.contact) == 0
    f = blob_field(surf)
    assert f.update(FakeContact(force_normal=0.5 * (lo + hi)), T, surf, task.tool, task.contact) > 0


def test_tilted_sponge_beyond_tolerance_removes_nothing(whiteboard):
    task, surf = whiteboard
    tol = np.deg2rad(task.contact.angle_tol_deg)
    f = blob_field(surf)
    T = tool_over(surf, 0.0, 0.0, height=-0.002, tilt=tol + np.deg2rad(5))
    assert f.update(FakeContact(), T, surf, task.tool, task.contact) == 0


def test_squeegee_needs_nominal_angle_and_both_ends(windscreen):
    task, surf = windscreen
    nominal = np.deg2rad(task.contact.nominal_angle_deg)
    ok = tool_over(surf, 0.0, 0.0, height=-0.002, tilt=nominal)
    f = blob_field(surf)
    assert f.update(FakeContact(), ok, surf, task.tool, task.contact) > 0
    # tilted 10 deg about the blade's long axis (tool x): stains stay
    for extra in (np.deg2rad(10), -np.deg2rad(10)):
        f = blob_field(surf)
        T = tool_over(surf, 0.0, 0.0, height=-0.002, tilt=nominal + extra)
        assert f.update(FakeContact(), T, surf, task.tool, task.contact) == 0
        assert f.n_remaining == f.n_initial
    # one blade end lifted
    f = blob_field(surf)
    assert f.update(FakeContact(ends_touching=(True, False)), ok, surf, task.tool, task.contact) == 0


def test_squeegee_footprint_is_a_thin_band(windscreen):
    task, surf = windscreen
    f = StainField([StainShape("blob", [(0.0, 0.0)], radii=(0.12, 0.12))], surf.size, 0.005)
    T = tool_over(surf, 0.0, 0.0, height=-0.002, tilt=np.deg2rad(task.contact.nominal_angle_deg))
    removed = f.update(FakeContact(), T, surf, task.tool, task.contact)
    L = task.tool.squeegee.blade_length
    assert 0 < removed <= (L / 0.005 + 2) * 3  # a band of at most ~2-3 cells across the blade


def test_contact_angles_convention():
    n = np.array([0.0, 0.0, 1.0])
    R0 = np.diag([1.0, -1.0, -1.0])
    assert contact_angles(R0, n) == pytest.approx((0.0, 0.0), abs=1e-12)
    a, b = contact_angles(R0 @ _rx(0.3), n)
    assert a == pytest.approx(0.3) and b == pytest.approx(0.0, abs=1e-12)


def test_safety_monitor_flags_over_force_non_tool_contact_and_joint_limits():
    q_min, q_max = -np.ones(3), np.ones(3)
    mon = SafetyMonitor(over_force=45.0, q_min=q_min, q_max=q_max)
    assert mon.check(0.0, FakeContact(force_normal=30.0), np.zeros(3)) == []
    ev = mon.check(0.1, FakeContact(force_normal=60.0), np.zeros(3))
    assert [e.kind for e in ev] == ["over_force"]
    assert mon.check(0.2, FakeContact(force_normal=61.0), np.zeros(3)) == []  # same onset
    mon.check(0.3, FakeContact(force_normal=10.0), np.zeros(3))
    assert [e.kind for e in mon.check(0.4, FakeContact(force_normal=50.0), np.zeros(3))] == ["over_force"]
    assert [e.kind for e in mon.check(0.5, FakeContact(force_normal=5.0, non_tool_contact=True), np.zeros(3))] \
        == ["non_tool_contact"]
    assert [e.kind for e in mon.check(0.6, FakeContact(force_normal=5.0), np.array([0.0, 1.0, 0.0]))] \
        == ["joint_limit"]
    assert len(mon.events) == 4


def test_stroke_segmenter_splits_at_reversal_and_contact_loss():
    seg = StrokeSegmenter(min_travel=0.01, loss_time=0.05)
    ids = []
    t = 0.0
    for x in np.linspace(0, 0.1, 51):  # forward
        ids.append(seg.update(True, [x, 0, 0], t)[0]); t += 0.004
    for x in np.linspace(0.1, 0.0, 51)[1:]:  # back
        ids.append(seg.update(True, [x, 0, 0], t)[0]); t += 0.004
    assert ids[0] == 0 and ids[-1] == 1 and set(ids) == {0, 1}
    # a 20 ms contact gap keeps the stroke, a 200 ms gap ends it
    seg.update(False, [0, 0, 0], t); seg.update(False, [0, 0, 0], t + 0.02)
    assert seg.update(True, [0, 0.001, 0], t + 0.024) == (1, False)
    for k in range(60):
        seg.update(False, [0, 0, 0], t + 0.03 + 0.004 * k)
    assert seg.update(True, [0, 0, 0], t + 0.5) == (2, True)


def test_wipe_count_counts_each_stroke_once(whiteboard):
    task, surf = whiteboard
    f = blob_field(surf, r=0.02)
    weak = FakeContact(force_normal=1.0)  # in contact but below the band: counts as a wipe, removes nothing
    for stroke in range(2):
        f.begin_stroke(stroke)
        for x in np.linspace(-0.1, 0.1, 40):
            f.update(weak, tool_over(surf, x, 0.0, height=-0.002), surf, task.tool, task.contact)
        f.end_stroke()
    assert f.n_remaining == f.n_initial
    assert np.all(f.wipe_count[f.initial] == 2)
    # a valid stroke removes the cells (3rd wipe); strokes over the clean cells are not counted
    for stroke, contact in ((2, FakeContact()), (3, FakeContact())):
        f.begin_stroke(stroke)
        for x in np.linspace(-0.1, 0.1, 40):
            f.update(contact, tool_over(surf, x, 0.0, height=-0.002), surf, task.tool, task.contact)
    assert f.clean
    assert np.all(f.wipe_count[f.initial] == 3)


def test_stubborn_stain_needs_two_valid_strokes(whiteboard):
    task, surf = whiteboard
    f = StainField([StainShape("blob", [(0.0, 0.0)], radii=(0.02, 0.02), passes=2)], surf.size, 0.005)
    T = tool_over(surf, 0.0, 0.0, height=-0.002)
    f.begin_stroke(0)
    assert f.update(FakeContact(), T, surf, task.tool, task.contact) == 0
    assert f.update(FakeContact(), T, surf, task.tool, task.contact) == 0  # same stroke: no second pass
    f.begin_stroke(1)
    assert f.update(FakeContact(), T, surf, task.tool, task.contact) == f.n_initial
    assert f.clean


def test_spec_passes_drawn_per_stain():
    shapes = generate_stains(StainSpec(count=(10, 10), passes=(1, 3)), (0.6, 0.6), 3)
    assert {s.passes for s in shapes} <= {1, 2, 3} and len({s.passes for s in shapes}) > 1
