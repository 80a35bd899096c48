"""The torque-controlled MuJoCo plant: an arm holding a wiping tool in front of a task surface.

One :class:`Plant` per episode worker. Time step 1 ms (``implicitfast``); joint torques are
applied through motor actuators whose ``forcerange`` is the arm's effort limit, so commands are
clipped as on the real drive. Measured joint torque is the applied actuator torque plus seeded
Gaussian noise. Contact ground truth comes from ``mj_contactForce``.

Stains are drawn as a texture on the surface's visual mesh: :meth:`Plant.set_stain_texture`
takes an RGB image covering the surface's local (x, y) rectangle (pixel centres from
:meth:`Plant.texture_pixel_coords`) and uploads it to the renderer; physics is unaffected.

The plant mounts the task's tool on the robot model it is given (``RobotModel.set_tool``) and
shares the joint armature with it, so build the controller from the same ``RobotModel``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from scp_wbc.sim.scene import (
    SURFACE_GEOM,
    STAIN_TEXTURE,
    TOOL_BODY,
    TOOL_SITE,
    PlantMismatch,
    base_texture,
    build_spec,
    stain_texture_pixel_coords,
)
from scp_wbc.sim.task import TaskConfig
from scp_wbc.sim.tools import blade_ends, mount_tool

__all__ = ["ContactPoint", "ContactState", "DEFAULT_ARMATURE", "Plant", "PlantMismatch"]

#: A sponge end "touches" when a contact lies in the outer 20 % of the pad's length (tool x).
SPONGE_END_ZONE = 0.2

#: Rotor inertia (kg m^2) per joint used when the robot model has none.
DEFAULT_ARMATURE = 0.02


@dataclass
class ContactPoint:
    """One MuJoCo contact between the tool (or a robot link) and the surface.

    ``force_world``: force on the robot/tool from the surface (N, world); ``force_normal``: its
    component along the surface normal (N); ``geom``: the robot-side geom name.
    """

    position: np.ndarray
    force_world: np.ndarray
    force_normal: float
    geom: str
    penetration: float


@dataclass
class ContactState:
    """Tool-surface contact summary (ground truth).

    ``force_world`` (3,) N: total force on the tool from the surface, world frame;
    ``force_normal`` N >= 0: its component along the surface normal at each contact, summed;
    ``points`` (k, 3): contact positions; ``ends_touching``: (first, last) blade end in contact
    (squeegee: end lip segments; sponge: contacts near the -x / +x ends of the pad);
    ``non_tool_contact``: a robot link touches the surface.
    """

    force_normal: float = 0.0
    force_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    in_contact: bool = False
    ends_touching: tuple[bool, bool] = (False, False)
    non_tool_contact: bool = False
    contacts: list[ContactPoint] = field(default_factory=list)

    @property
    def uniform(self) -> bool:
        """Both blade ends touch (the squeegee's contact counts as uniform)."""
        return bool(self.ends_touching[0] and self.ends_touching[1])


class Plant:
    """MuJoCo simulation of ``robot`` with ``task``'s tool and surface.

    Args:
        robot: the controller's :class:`~scp_wbc.robot.RobotModel`; the task's tool is mounted on
            it (``set_tool``) so the controller model and the plant share the tool frame.
        task: the task config; the surface pose is taken relative to ``robot.base_pose``.
        dt: physics time step s.
        mismatch: plant-only model differences (the controller keeps the nominal model).
        torque_noise_std: N m, std of the noise on :meth:`measured_torque`.
        seed: seed of the measurement noise.
        render_size: (h, w) px of camera images (``None``: the task's ``cameras.size``).
        texture_size: (h, w) px of the stain texture on the surface.
        armature: (n,) reflected rotor inertia per joint, kg m^2. ``None``: the robot model's
            ``model.armature`` if any is non-zero, else :data:`DEFAULT_ARMATURE`. The value is
            written into the robot's Pinocchio model too (Pinocchio's rnea/crba/aba include it),
            so controller and plant keep the same mass matrix. Without rotor inertia the light
            wrist links chatter against a frictional contact at 1 ms.
    """

    def __init__(self, robot, task: TaskConfig, *, dt: float = 1e-3, mismatch: PlantMismatch | None = None,
                 torque_noise_std: float = 0.0, seed: int = 0, render_size: tuple[int, int] | None = (96, 96),
                 texture_size: tuple[int, int] = (256, 256), armature: np.ndarray | float | None = None):
        self.robot = robot
        if armature is None:
            cur = np.asarray(robot.model.armature, float)
            armature = cur if np.any(cur > 0) else DEFAULT_ARMATURE
        robot.model.armature[:] = np.broadcast_to(np.asarray(armature, float), (robot.n,))
        self.task = task
        self.dt = float(dt)
        self.mismatch = mismatch or PlantMismatch()
        self.torque_noise_std = float(torque_noise_std)
        self._rng = np.random.default_rng(seed)
        mount_tool(robot, task.tool)
        self.surface = task.make_surface(robot.base_pose)
        self.spec, self.info = build_spec(robot, task, self.surface, dt=dt, mismatch=self.mismatch,
                                          texture_size=texture_size)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.joint_names])
        self._vadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in robot.joint_names])
        self._act = np.array([m.actuator(f"motor_{n}").id for n in robot.joint_names])
        self._tool_site = m.site(TOOL_SITE).id
        self._tool_body = m.body(TOOL_BODY).id
        self._surface_geom = m.geom(SURFACE_GEOM).id
        self._tool_geoms = {m.geom(g).id for g in self.info.tool_geoms}
        self._end_geoms = None if self.info.blade_end_geoms is None else tuple(
            m.geom(g).id for g in self.info.blade_end_geoms)
        robot_bodies = {m.body(b).id for b in self.info.robot_bodies if b}
        self._robot_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies
                             and g not in self._tool_geoms and m.geom_contype[g] != 0}
        self._ext_force = np.zeros(3)
        self._ext_torque = np.zeros(3)
        self._ext_active = False
        self.render_size = tuple(render_size) if render_size is not None else tuple(task.cameras.size)
        self._renderer: mujoco.Renderer | None = None
        self._tex_id = m.texture(STAIN_TEXTURE).id
        self.camera_names = list(task.cameras.names)
        self._force_buf = np.zeros(6)
        self.reset(robot.q_home)

    # ---- state ----------------------------------------------------------------------------
    def reset(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Set the arm to ``q`` (rad), ``dq`` (rad/s, default zero); tool springs at rest."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = np.asarray(q, float)
        if dq is not None:
            self.data.qvel[self._vadr] = np.asarray(dq, float)
        self.clear_external_wrench()
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions (rad), arm order."""
        return self.data.qpos[self._qadr].copy()

    @property
    def dq(self) -> np.ndarray:
        """Arm joint velocities (rad/s)."""
        return self.data.qvel[self._vadr].copy()

    @property
    def applied_torque(self) -> np.ndarray:
        """Actuator torques applied in the last step (N m), after the effort-limit clipping."""
        return self.data.actuator_force[self._act].copy()

    def measured_torque(self) -> np.ndarray:
        """Joint-torque sensor reading: applied torque + N(0, torque_noise_std^2) (N m)."""
        tau = self.applied_torque
        if self.torque_noise_std > 0:
            tau = tau + self._rng.normal(0.0, self.torque_noise_std, tau.shape)
        return tau

    def step(self, tau: np.ndarray, n: int = 1) -> None:
        """Apply joint torques ``tau`` (N m, clipped to +-tau_max by the actuators) for ``n`` steps."""
        self.data.ctrl[self._act] = np.asarray(tau, float)
        for _ in range(int(n)):
            if self._ext_active:
                self._update_external_wrench()
            mujoco.mj_step(self.model, self.data)

    def tool_pose(self) -> np.ndarray:
        """World pose (4x4) of the tool site (the pinocchio frame ``tool``)."""
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self._tool_site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self._tool_site]
        return T

    def tool_velocity(self) -> np.ndarray:
        """(6,) tool-site twist [v; w] in the world frame (m/s, rad/s)."""
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._tool_site, vel, 0)
        return np.concatenate([vel[3:], vel[:3]])

    def compression(self) -> np.ndarray:
        """Compression of the tool's compliant joints (m, >= 0): sponge pad or lip segments."""
        m = self.model
        adr = [m.jnt_qposadr[m.joint(j).id] for j in self.info.compliance_joints]
        return -self.data.qpos[adr].copy()

    # ---- contact --------------------------------------------------------------------------
    def contact(self) -> ContactState:
        """Ground-truth tool-surface contact (see :class:`ContactState`)."""
        m, d = self.model, self.data
        rows = []  # (geom, position, force on the robot side, penetration)
        non_tool = False
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self._surface_geom not in (g1, g2):
                continue
            other = g2 if g1 == self._surface_geom else g1
            if other in self._robot_geoms:
                non_tool = True
            elif other not in self._tool_geoms:
                continue
            mujoco.mj_contactForce(m, d, i, self._force_buf)
            f_world = c.frame.reshape(3, 3).T @ self._force_buf[:3]  # force on geom2 from geom1
            rows.append((other, c.pos.copy(), f_world if other == g2 else -f_world, float(-c.dist)))
        pts: list[ContactPoint] = []
        if rows:
            pos = np.array([r[1] for r in rows])
            x, y, _ = self.surface.project(pos)
            normals = self.surface.normal(x, y).reshape(-1, 3)
            for (g, p, f, pen), n in zip(rows, normals):
                pts.append(ContactPoint(p, f, float(f @ n), m.geom(g).name, pen))
        tool_rows = [(r, pt) for r, pt in zip(rows, pts) if r[0] in self._tool_geoms]
        total = np.sum([pt.force_world for _, pt in tool_rows], axis=0) if tool_rows else np.zeros(3)
        fn_sum = float(sum(pt.force_normal for _, pt in tool_rows))
        tool_geoms_hit = {r[0] for r, _ in tool_rows}
        if self._end_geoms is not None:
            end_hit = [self._end_geoms[0] in tool_geoms_hit, self._end_geoms[1] in tool_geoms_hit]
        elif tool_rows:
            T = self.tool_pose()
            xs = np.array([(pt.position - T[:3, 3]) @ T[:3, 0] for _, pt in tool_rows])
            zone = blade_ends(self.task.tool)[1, 0] * (1 - 2 * SPONGE_END_ZONE)
            end_hit = [bool(np.any(xs <= -zone)), bool(np.any(xs >= zone))]
        else:
            end_hit = [False, False]
        return ContactState(
            force_normal=max(fn_sum, 0.0), force_world=total,
            points=np.array([pt.position for _, pt in tool_rows]).reshape(-1, 3),
            in_contact=bool(tool_rows), ends_touching=(bool(end_hit[0]), bool(end_hit[1])),
            non_tool_contact=non_tool, contacts=pts)

    # ---- disturbances -----------------------------------------------------------------------
    def apply_external_wrench(self, force_world, torque_world=(0.0, 0.0, 0.0)) -> None:
        """Push on the tool with ``force_world`` N at the tool point and ``torque_world`` N m
        (world frame) until :meth:`clear_external_wrench`."""
        self._ext_force = np.asarray(force_world, float).copy()
        self._ext_torque = np.asarray(torque_world, float).copy()
        self._ext_active = True
        self._update_external_wrench()

    def clear_external_wrench(self) -> None:
        self._ext_force[:] = 0.0
        self._ext_torque[:] = 0.0
        self._ext_active = False
        self.data.xfrc_applied[:] = 0.0

    def _update_external_wrench(self) -> None:
        # xfrc_applied acts at the body's CoM: move the force from the tool point there
        lever = self.data.site_xpos[self._tool_site] - self.data.xipos[self._tool_body]
        self.data.xfrc_applied[self._tool_body, :3] = self._ext_force
        self.data.xfrc_applied[self._tool_body, 3:] = self._ext_torque + np.cross(lever, self._ext_force)

    # ---- rendering and stains ----------------------------------------------------------------
    def _get_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            h, w = self.render_size
            try:
                self._renderer = mujoco.Renderer(self.model, height=h, width=w)
            except Exception as exc:  # no OpenGL platform loaded
                raise RuntimeError(
                    f"cannot create an offscreen renderer ({exc}); set MUJOCO_GL=egl (or osmesa) "
                    "before mujoco is first imported") from exc
        return self._renderer

    def render(self, camera: str) -> np.ndarray:
        """RGB image (H, W, 3) uint8 from camera ``wrist``, ``front`` or ``side``."""
        if camera not in ("wrist", "front", "side"):
            raise ValueError(f"unknown camera '{camera}'; cameras are wrist, front, side")
        r = self._get_renderer()
        r.update_scene(self.data, camera=camera)
        return r.render().copy()

    @property
    def stain_texture_size(self) -> tuple[int, int]:
        """(H, W) of the surface texture that :meth:`set_stain_texture` writes."""
        return self.info.texture_size

    def base_texture(self) -> np.ndarray:
        """The clean surface's texture image (H, W, 3) uint8."""
        return base_texture(self.task, self.info.texture_size)

    def texture_pixel_coords(self) -> tuple[np.ndarray, np.ndarray]:
        """Local surface (x, y) in m of every texture pixel centre, each (H, W); columns run along
        local x, rows along local y (row 0 at y = -b/2)."""
        return stain_texture_pixel_coords(self.surface, self.info.texture_size)

    def stain_texture(self) -> np.ndarray:
        """A copy of the texture image (H, W, 3) uint8 the surface shows now."""
        h, w = self.info.texture_size
        adr = self.model.tex_adr[self._tex_id]
        return self.model.tex_data[adr: adr + h * w * 3].reshape(h, w, 3).copy()

    def set_stain_texture(self, rgb: np.ndarray) -> None:
        """Show ``rgb`` (H, W, 3) uint8 on the surface.

        The image covers the surface's local (x, y) rectangle (see :meth:`texture_pixel_coords`);
        the texture lives in ``model.tex_data`` and is re-uploaded to the renderer's GL context,
        so the next :meth:`render` shows it. Size must be :attr:`stain_texture_size`.
        """
        rgb = np.asarray(rgb)
        h, w = self.info.texture_size
        if rgb.shape != (h, w, 3) or rgb.dtype != np.uint8:
            raise ValueError(f"stain texture must be uint8 of shape {(h, w, 3)}, got {rgb.dtype} {rgb.shape}")
        m = self.model
        adr = m.tex_adr[self._tex_id]
        m.tex_data[adr: adr + h * w * 3] = rgb.reshape(-1)
        if self._renderer is not None:
            r = self._renderer
            if getattr(r, "_gl_context", None) is not None:
                r._gl_context.make_current()
            mujoco.mjr_uploadTexture(m, r._mjr_context, self._tex_id)

    def close(self) -> None:
        """Release the renderer (GL context)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):  # pragma: no cover - best effort cleanup
        try:
            self.close()
        except Exception:
            pass
