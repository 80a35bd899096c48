"""Stroke planning covers the stains with human-like choices; the operator's references are smooth."""

import numpy as np
import pytest

from scp_wbc.expert.operator import ScriptedOperator, sample_moves
from scp_wbc.expert.planner import PlannerConfig, plan_strokes, stroke_yaw
from scp_wbc.sim.stains import StainField, generate_stains, tool_footprint
from scp_wbc.sim.task import load_task


class IdealContact:
    in_contact = True
    force_normal = 10.0
    ends_touching = (True, True)
    non_tool_contact = False


def ideal_sweep(op, field, surface, task):
    """Apply the operator's whole trajectory as if the tool followed it exactly."""
    tr = op.traj
    c = IdealContact()
    c.force_normal = float(task.contact.force_ref)
    for k in range(0, tr.n, 4):
        if tr.active[k]:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = tr.rot[k], tr.pos[k]
            field.update(c, T, surface, task.tool, task.contact)


@pytest.mark.parametrize("name", ["whiteboard", "freeform", "windscreen"])
def test_planned_strokes_cover_all_stains(name):
    task = load_task(name)
    surf = task.make_surface()
    for seed in range(6):
        shapes = generate_stains(task.stains, surf.size, seed)
        for s in shapes:
            s.passes = 1
        field = StainField(shapes, surf.size, task.stains.cell_size)
        op = ScriptedOperator(task, surf, field, np.random.default_rng(seed))
        T0 = np.eye(4)
        F = np.asarray(surf.frame(0.0, 0.0)).reshape(3, 3)
        T0[:3, :3] = F @ np.diag([1.0, -1.0, -1.0])
        T0[:3, 3] = np.asarray(surf.point(0.0, 0.0)).reshape(3) + 0.05 * F[:, 2]
        op.reset(T0, 0.0)
        ideal_sweep(op, field, surf, task)
        assert field.clean, f"{name} seed {seed}: {field.n_remaining} of {field.n_initial} cells left"
        # references: start at the tool, finite, bounded acceleration, contact phases hold the task force
        tr = op.traj
        assert np.linalg.norm(tr.pos[0] - T0[:3, 3]) < 1e-6
        assert np.all(np.isfinite(tr.twist)) and np.all(np.isfinite(tr.accel))
        assert np.abs(tr.accel[:, :3]).max() < 5.0
        wipe = np.array([k == "wipe" for k in tr.kinds])
        assert np.allclose(tr.force[wipe], task.contact.force_ref)
        speed = np.linalg.norm(tr.twist[wipe, :3], axis=1)
        assert speed.max() <= PlannerConfig().speed[1] * 1.1 * 1.05


def test_lane_choices_stay_in_human_ranges():
    task = load_task("whiteboard")
    surf = task.make_surface()
    cfg = PlannerConfig()
    fp = tool_footprint(task.tool)
    for seed in range(10):
        field = StainField(generate_stains(task.stains, surf.size, seed), surf.size)
        plan = plan_strokes(field.dirty, field.xs, field.ys, field.cell_size, surf.size, (fp.half_x, fp.half_y),
                            "sponge", np.zeros(2), 0.0, cfg, np.random.default_rng(seed))
        for cl in plan.clusters:
            assert cfg.overlap[0] <= cl.overlap <= cfg.overlap[1]
            assert cl.spacing == pytest.approx(2 * fp.half_x / cl.overlap)
            assert abs(np.arctan2(np.sin(cl.yaw), np.cos(cl.yaw))) <= np.pi / 2 + 1e-9
            for ln in cl.lanes:
                assert cfg.speed[0] * 0.9 <= ln.speed <= cfg.speed[1] * 1.1
                assert np.all(np.abs(ln.start) <= np.array(surf.size) / 2 - cfg.edge_margin + 1e-9)
            # sponge lanes alternate direction (back and forth)
            d = [ln.end - ln.start for ln in cl.lanes]
            for a, b in zip(d[:-1], d[1:]):
                assert a @ b < 0


def test_squeegee_lanes_go_one_way_and_lift_between():
    task = load_task("windscreen")
    surf = task.make_surface()
    fp = tool_footprint(task.tool)
    for seed in range(10):
        field = StainField(generate_stains(task.stains, surf.size, seed), surf.size)
        plan = plan_strokes(field.dirty, field.xs, field.ys, field.cell_size, surf.size, (fp.half_x, fp.half_y),
                            "squeegee", np.zeros(2), 0.0, PlannerConfig(), np.random.default_rng(seed))
        for cl in plan.clusters:
            assert cl.lift_between
            for ln in cl.lanes:
                assert (ln.end - ln.start) @ cl.direction > 0


def test_stroke_yaw_points_tool_y_along_direction():
    for th in np.linspace(-3, 3, 13):
        d = np.array([np.cos(th), np.sin(th)])
        for flip in (False, True):
            psi = stroke_yaw(d, flip)
            ey = np.array([-np.sin(psi), -np.cos(psi)])
            assert ey @ d == pytest.approx(-1.0 if flip else 1.0)


def test_operator_rewipes_a_stubborn_lane_and_stops_when_clean():
    """Ideal tracking (tool = reference): a 2-pass stain is wiped back at once, then the operator lifts."""
    from scp_wbc.sim.stains import StainShape, StrokeSegmenter

    task = load_task("whiteboard")
    surf = task.make_surface()
    field = StainField([StainShape("blob", [(0.05, 0.05)], radii=(0.02, 0.02), passes=2)], surf.size, 0.005)
    op = ScriptedOperator(task, surf, field, np.random.default_rng(0))
    T = np.eye(4)
    F = np.asarray(surf.frame(0.0, 0.0)).reshape(3, 3)
    T[:3, :3] = F @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = np.asarray(surf.point(0.0, 0.0)).reshape(3) + 0.05 * F[:, 2]
    op.reset(T, 0.0)
    seg = StrokeSegmenter()
    c = IdealContact()
    t, dt = 0.0, op.dt
    clean_at = None
    while not op.done and t < 30.0:
        ref, cf = op.step(t, T)
        T = ref.pose
        if int(round(t / dt)) % 4 == 0:
            c.in_contact = bool(cf.active)
            sid, new = seg.update(c.in_contact, T[:3, 3], t)
            if new:
                field.begin_stroke(sid)
            field.update(c, T, surf, task.tool, task.contact)
            if field.clean and clean_at is None:
                clean_at = t
        t += dt
    assert field.clean and op.done
    assert op.n_plans == 1 and sum(op._rewipes.values()) >= 1
    assert t - clean_at < 2.0  # releases and lifts right after the surface is clean
    assert np.all(field.wipe_count[field.initial] >= 2)
