"""How far a policy's predicted positions move when its proprioception is that of a moved surface.

    python examples/proprio_sensitivity.py DATA CHECKPOINT... --task whiteboard [--offset-mm 5 --tilt-deg 2]

``scp-wbc eval --surface-offset-mm O --surface-tilt-deg A`` moves the task's surface by O along
its normal and tilts it by A about its local x axis through its centre; a tool that follows it
(SCP re-registers the surface from contact) is moved by the same rigid motion. This script
applies that motion to the observations of samples drawn from DATA (a demonstration buffer;
use demonstrations the policy was not trained on)
and samples each policy again with the same initial noise and the same images:

- ``pose``: the observed tool position and orientation of both observation steps moved;
- ``joints``: the observed joints moved by the tool Jacobian's pseudo-inverse for the same motion
  (first order; ``RobotModel.frame_jacobian`` of the task's tool frame);
- ``both``: the two together, as on the moved surface.

It prints, per checkpoint and motion (offset alone, tilt alone, both), the mean over samples and
the 16 predicted positions of the prediction's shift in the surface's plane (mm) and its mean
shift along the surface normal (mm; the tool itself moves by the printed ``tool moves`` figure).
A policy that does not observe a key gets 0 for it. The first line checks that the robot's tool
frame reproduces the recorded tool position (mm): the joint motion is only meaningful if it does.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from scp_wbc.data import ReplayBuffer
from scp_wbc.eval.runner import Disturbances, displaced_task
from scp_wbc.policy.checkpoint import load_checkpoint
from scp_wbc.policy.dataset import SequenceDataset
from scp_wbc.policy.diffusion import tilt_rot6d
from scp_wbc.robot import RobotModel, load_robot
from scp_wbc.sim.surfaces import pose_matrix
from scp_wbc.sim.task import TaskConfig, load_task
from scp_wbc.sim.tools import mount_tool


def surface_motion(task: TaskConfig, offset: float, tilt_deg: float) -> np.ndarray:
    """4x4 world motion that takes ``task``'s surface to where ``eval`` moves it (``displaced_task``)."""
    moved = displaced_task(task, Disturbances(surface_offset=offset, surface_tilt_deg=tilt_deg))
    before = pose_matrix(task.surface.pose.xyz, task.surface.pose.rpy_deg)
    return pose_matrix(moved.surface.pose.xyz, moved.surface.pose.rpy_deg) @ np.linalg.inv(before)


def moved_proprio(proprio: torch.Tensor, motion: np.ndarray, robot: RobotModel, slices: dict[str, slice | None],
                  which: str) -> torch.Tensor:
    """(B, T, P) raw proprioception with the tool moved by ``motion`` (world, m): ``which`` is pose / joints / both.

    The joints move by ``pinv(J) @ twist``, the twist of the tool frame (world-aligned, at its origin
    as the robot's forward kinematics places it) under ``motion``.
    """
    out = proprio.clone()
    rot = torch.as_tensor(motion[:3, :3], dtype=proprio.dtype)
    ps, rs, js = slices["tool_pos"], slices["tool_rot6d"], slices["joint_pos"]
    if which in ("pose", "both"):
        if ps is not None:
            p = proprio[..., ps]
            out[..., ps] = p @ rot.T + torch.as_tensor(motion[:3, 3], dtype=proprio.dtype)
        if rs is not None:
            b = proprio.shape[0]
            out = tilt_rot6d(out, rot.expand(b, 3, 3).contiguous(), rs)
    if which in ("joints", "both") and js is not None:
        rotvec = Rotation.from_matrix(motion[:3, :3]).as_rotvec()
        for i in range(proprio.shape[0]):
            for t in range(proprio.shape[1]):
                q = proprio[i, t, js].double().numpy()
                p = robot.frame_pose(q)[:3, 3]
                twist = np.r_[motion[:3, :3] @ p + motion[:3, 3] - p, rotvec]
                dq = np.linalg.pinv(robot.frame_jacobian(q)) @ twist
                out[i, t, js] = proprio[i, t, js] + torch.as_tensor(dq, dtype=proprio.dtype)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path, help="demonstration buffer (zarr)")
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--task", required=True, help="task name or YAML (surface pose, tool frame)")
    ap.add_argument("--robot", default="iiwa14")
    ap.add_argument("--offset-mm", type=float, default=5.0)
    ap.add_argument("--tilt-deg", type=float, default=2.0)
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    task = load_task(args.task)
    robot = load_robot(args.robot)
    mount_tool(robot, task.tool)
    surf = np.asarray(pose_matrix(task.surface.pose.xyz, task.surface.pose.rpy_deg), float)
    normal, plane = surf[:3, 2], surf[:3, :2]
    motions = {f"offset {args.offset_mm:g} mm": surface_motion(task, args.offset_mm / 1e3, 0.0),
               f"tilt {args.tilt_deg:g} deg": surface_motion(task, 0.0, args.tilt_deg),
               "both": surface_motion(task, args.offset_mm / 1e3, args.tilt_deg)}
    rb = ReplayBuffer.open(args.data, "r")
    for path in args.checkpoints:
        ck = load_checkpoint(path)
        policy = ck.deployed()
        policy.eval()
        ds = SequenceDataset(rb, ck.config, list(range(rb.n_episodes)))
        idx = torch.from_numpy(np.random.default_rng(args.seed).permutation(len(ds))[:args.samples].astype(np.int64))
        batch = ds.get_batch(idx)
        sm = ds.shape_meta
        slices = {k: sm.proprio_slice(k) for k in ("tool_pos", "tool_rot6d", "joint_pos")}
        prop = batch["proprio"]
        if slices["tool_pos"] is not None and slices["joint_pos"] is not None:
            q, p = prop[0, -1, slices["joint_pos"]].double().numpy(), prop[0, -1, slices["tool_pos"]].double().numpy()
            fk = np.linalg.norm(robot.frame_pose(q)[:3, 3] - p) * 1e3
            print(f"{path}: tool frame against the recorded tool position {fk:.2f} mm")

        def sample(proprio: torch.Tensor) -> np.ndarray:
            gen = torch.Generator().manual_seed(args.seed + 999)
            with torch.no_grad():
                return policy.sample_actions(batch["images"], proprio, gen).cpu().double().numpy()[..., :3]

        own = sample(prop)
        print(f"{path}: {len(idx)} samples")
        tool = prop[:, -1, slices["tool_pos"]].double().numpy() if slices["tool_pos"] is not None else None
        for name, motion in motions.items():
            moved_by = "" if tool is None else \
                f" (tool moves {np.linalg.norm(tool @ motion[:3, :3].T + motion[:3, 3] - tool, axis=1).mean() * 1e3:.1f} mm)"
            cells = []
            for which in ("pose", "joints", "both"):
                d = sample(moved_proprio(prop, motion, robot, slices, which)) - own
                in_plane = np.linalg.norm(d @ plane, axis=-1).mean() * 1e3
                along = (d @ normal).mean() * 1e3
                cells.append(f"{which} {in_plane:.2f} / {along:+.2f}")
            print(f"  {name}{moved_by}: in plane / along the normal (mm): " + ", ".join(cells), flush=True)


if __name__ == "__main__":
    main()
