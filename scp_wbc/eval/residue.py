"""Whether the stain a failed trial left could be seen in the policy's camera images.

A trial succeeds only when every stained cell (5 mm on the three tasks) is gone. What is left
is often a handful of cells, under a pixel wide in the fixed cameras' 96x96 images. The policy
decides where to wipe from those images, so a residue it cannot see is one it cannot go back
for. :func:`residue_views` measures it in the rendered image: the scene is rendered as it is
(the stain texture showing the cells left) and again with the residue wiped off (the clean
texture), and the pixels whose colour changes are counted, per camera.

The figures are of one robot pose (where the episode ended): the wrist camera sees more of the
surface from some poses than from others, so they say what the policy saw at the end, not
everything it could have seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

#: a pixel shows the residue when its colour changes by more than this (sum over R, G, B of
#: the absolute change, 0-765; the marker colour on the clean surface differs by about 560)
VISIBLE_DELTA = 60


@dataclass(frozen=True)
class ResidueView:
    """What one camera shows of the stain left.

    Attributes:
        camera: camera name.
        pixels: pixels whose colour changes by more than ``VISIBLE_DELTA`` when the residue is
            wiped off (0: the camera does not show it).
        max_delta: the largest change of one pixel (sum over R, G, B, 0-765).
        in_crop: those of ``pixels`` inside the centre crop the policy looks at (all of them
            when no crop is given).
    """

    camera: str
    pixels: int
    max_delta: int
    in_crop: int

    def to_json(self) -> dict[str, Any]:
        return {"camera": self.camera, "pixels": int(self.pixels), "max_delta": int(self.max_delta),
                "in_crop": int(self.in_crop)}


def residue_views(plant: Any, shown: np.ndarray, clean: np.ndarray, cameras: Sequence[str],
                  visible_delta: int = VISIBLE_DELTA, crop: tuple[int, int] | None = None
                  ) -> list[ResidueView]:
    """Render each camera with the texture ``shown`` (H, W, 3 uint8: the surface with its
    residue) and with ``clean`` (the surface without it) at the plant's current state.

    ``crop``: (h, w) px of the centre crop of the rendered image the policy sees (its
    ``encoder.crop``, in rendered pixels), for :attr:`ResidueView.in_crop`. The texture the
    plant showed before is restored afterwards.
    """
    before = plant.stain_texture()
    views = []
    try:
        plant.set_stain_texture(np.asarray(shown, np.uint8))
        dirty = {c: plant.render(c).astype(np.int16) for c in cameras}
        plant.set_stain_texture(np.asarray(clean, np.uint8))
        for c in cameras:
            delta = np.abs(plant.render(c).astype(np.int16) - dirty[c]).sum(-1)
            vis = delta > visible_delta
            views.append(ResidueView(c, int(vis.sum()), int(delta.max(initial=0)), int(_centre(vis, crop).sum())))
    finally:
        plant.set_stain_texture(before)
    return views


def _centre(img: np.ndarray, crop: tuple[int, int] | None) -> np.ndarray:
    if crop is None:
        return img
    h, w = img.shape[:2]
    ch, cw = min(int(crop[0]), h), min(int(crop[1]), w)
    r, c = (h - ch) // 2, (w - cw) // 2
    return img[r:r + ch, c:c + cw]


def dirty_mask(xs: np.ndarray, ys: np.ndarray, cells_xy: Any, cell_size: float) -> np.ndarray:
    """(len(xs), len(ys)) bool grid with the cells whose centres are listed in ``cells_xy`` (k, 2,
    surface-local m, as a run log's ``meta["cells_left_xy"]``) set."""
    mask = np.zeros((len(xs), len(ys)), bool)
    c = np.asarray(cells_xy, float).reshape(-1, 2)
    if len(c):
        i = np.clip(np.rint((c[:, 0] - xs[0]) / cell_size).astype(int), 0, len(xs) - 1)
        j = np.clip(np.rint((c[:, 1] - ys[0]) / cell_size).astype(int), 0, len(ys) - 1)
        mask[i, j] = True
    return mask


def seen(views: Sequence[ResidueView]) -> bool:
    """True when the residue shows (one pixel or more) inside the crop of at least one camera."""
    return any(v.in_crop > 0 for v in views)


def log_stain_field(log: Any, task: Any) -> Any:
    """The :class:`~scp_wbc.sim.stains.StainField` of a run log's layout (``meta["layout"]``) on
    ``task``'s surface, as it was at the start (every cell of the layout stained)."""
    from scp_wbc.sim.stains import StainField, layout_from_json

    return StainField(layout_from_json(log.meta["layout"]), task.surface.size, task.stains.cell_size)


def log_residue_views(log: Any, cameras: Sequence[str], plant: Any = None,
                      visible_delta: int = VISIBLE_DELTA, crop: tuple[int, int] | None = None
                      ) -> tuple[list[ResidueView], Any]:
    """:func:`residue_views` of a run log's end, rebuilt from the log: the task, robot and
    disturbances of ``log.meta``, the stain layout and the cells left
    (``meta["layout"]``, ``meta["cells_left_xy"]``) and the last joint configuration.

    ``plant``: a plant of the same task, robot and disturbances to reuse (built if None).
    Returns ``(views, plant)``. Raises ``KeyError`` for a log without a layout.
    """
    from scp_wbc.eval.runner import Disturbances, displaced_task
    from scp_wbc.expert.episode import StainDrawer, prepare_robot_and_plant
    from scp_wbc.robot.model import load_robot
    from scp_wbc.sim.task import load_task
    from scp_wbc.sim.tools import mount_tool

    m = log.meta
    task = load_task(m["task"])
    if plant is None:
        dist = Disturbances(**{k: (tuple(v) if isinstance(v, list) else v)
                               for k, v in (m.get("disturbances") or {}).items()})
        robot = load_robot(m["robot"])
        mount_tool(robot, task.tool)
        plant = prepare_robot_and_plant(robot, displaced_task(task, dist), seed=0)
    field = log_stain_field(log, task)
    field.dirty = dirty_mask(field.xs, field.ys, m.get("cells_left_xy") or [], field.cell_size)
    plant.reset(np.asarray(log.q[-1], float))
    before = plant.stain_texture()
    StainDrawer(plant, field, task.stains.color).draw(force=True)
    shown = plant.stain_texture()
    plant.set_stain_texture(before)
    return residue_views(plant, shown, plant.base_texture(), cameras, visible_delta, crop), plant


def intent_shift(policy: Any, history: dict[str, Any], images_a: dict[str, np.ndarray],
                 images_b: dict[str, np.ndarray], seeds: Sequence[int] = (0, 1, 2, 3)) -> float:
    """How far (m) the policy's intents move between two sets of images, all else equal.

    ``history``: the proprioception of ``policy.predict``'s dict form (``tool_pos``, ``tool_quat``,
    ``joint_pos``, ``force_est``: (T, .) arrays); ``images_a`` / ``images_b``: {camera: (T, H, W, 3)
    uint8}. Both are predicted with the same noise seeds; returns the mean over the seeds of the
    mean distance between the two predictions' positions. Near 0: the policy did not react to
    what differs between the images (a residue it does not take in).
    """
    shifts = []
    for s in seeds:
        a = policy.predict({**history, "images": images_a}, seed=int(s)).positions
        b = policy.predict({**history, "images": images_b}, seed=int(s)).positions
        shifts.append(float(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1).mean()))
    return float(np.mean(shifts))
