"""Pose DMP: fit + 0.8 s rollout at 1 kHz of a 16-point segment, beside movement_primitives.

Fits AL-DMP + Geo-DMP (PoseDMP) and samples the reference at 1 kHz; the peer is
movement_primitives' CartesianDMP imitate + open_loop on the same stroke (bench extra; reported
as missing with the reason when the package cannot be imported)."""

from __future__ import annotations

import argparse

import numpy as np

from scp_wbc.bench import figure, median, time_calls_cpu


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per figure")


def stroke(n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A 0.2 m wiping stroke with a gently turning tool (world m, (w, x, y, z))."""
    from scp_wbc import quaternion as Q

    t = np.linspace(0.0, 1.0, n)
    p = np.stack([0.5 + 0.2 * t, 0.03 * np.sin(2 * np.pi * t), 0.3 + 0.01 * np.cos(np.pi * t)], axis=1)
    r = np.stack([np.pi + 0.1 * np.sin(np.pi * t), 0.05 * t, 0.2 * t], axis=1)
    return p, Q.make_continuous(Q.quat_from_rotvec(r))


def run(args: argparse.Namespace) -> list[dict]:
    from scp_wbc.dmp import PathSpeedProfile, PoseDMP, PoseState

    repeats = getattr(args, "repeats", 200)
    p, q = stroke()
    duration, rate = 0.8, 1000.0
    dmp = PoseDMP().fit(p, q)
    speed = dmp.length / duration
    start = PoseState(p[0], q[0], np.zeros(3), np.zeros(3))

    def ours():
        d = PoseDMP().fit(p, q)
        return d.plan(PathSpeedProfile.constant(speed, duration, rate, start_speed=0.0), start)

    def fit_only():
        PoseDMP().fit(p, q)

    def plan_only():
        dmp.plan(PathSpeedProfile.constant(speed, duration, rate, start_speed=0.0), start)

    samples = len(ours().t)
    wall, cpu = time_calls_cpu(ours, repeats)
    t_ours, c_ours = median(wall), median(cpu)
    fw, fc = time_calls_cpu(fit_only, repeats)
    rw, rc = time_calls_cpu(plan_only, repeats)
    figs = [
        figure("dmp", "fit_rollout_median", t_ours * 1e6, "us", points=16, samples=samples, rate_hz=rate,
               cpu_us=round(c_ours * 1e6, 1)),
        figure("dmp", "fit_median", median(fw) * 1e6, "us", points=16, cpu_us=round(median(fc) * 1e6, 1)),
        figure("dmp", "rollout_median", median(rw) * 1e6, "us", samples=samples, cpu_us=round(median(rc) * 1e6, 1)),
    ]
    try:
        from movement_primitives.dmp import CartesianDMP
    except Exception as exc:  # optional bench extra
        reason = f"movement_primitives not importable: {type(exc).__name__}: {exc}"
        figs.append(figure("dmp", "movement_primitives_median", float("nan"), "us", missing=reason))
        figs.append(figure("dmp", "ratio_vs_movement_primitives", float("nan"), "x", missing=reason))
        return figs
    T = np.linspace(0.0, duration, len(p))
    Y = np.concatenate([p, q], axis=1)  # pytransform3d quaternions are (w, x, y, z) too

    def theirs():
        d = CartesianDMP(execution_time=duration, dt=1.0 / rate, n_weights_per_dim=15, int_dt=1.0 / rate)
        d.imitate(T, Y)
        d.configure(start_y=Y[0], goal_y=Y[-1])
        return d.open_loop()

    their_samples = len(theirs()[0])
    tw, tc = time_calls_cpu(theirs, max(20, repeats // 4))
    t_theirs = median(tw)
    figs.append(figure("dmp", "movement_primitives_median", t_theirs * 1e6, "us", points=16, samples=their_samples,
                       step_function="rk4-cython", cpu_us=round(median(tc) * 1e6, 1)))
    figs.append(figure("dmp", "ratio_vs_movement_primitives", t_ours / t_theirs, "x", note="ours / theirs (wall)",
                       cpu_ratio=round(c_ours / median(tc), 4)))
    return figs
