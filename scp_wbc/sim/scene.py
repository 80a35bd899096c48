"""Build the MuJoCo scene with ``mujoco.MjSpec``: the robot from the controller's own URDF, the
tool at the flange, the task surface, cameras and lights.

Collision filtering (contype / conaffinity bits): the surface collides with robot links and
the tool; robot links and the tool do not collide with each other (no self-collision; the
controller keeps the arm away from itself through its posture and limits).

The surface has two geoms: an invisible collision geom (group 3; a box for planes, an
``hfield`` sampled from the height function otherwise, which MuJoCo collides on its top side
only) and a visual mesh with texture coordinates carrying the stain texture
(see :func:`stain_texture_pixel_coords`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from scp_wbc.quaternion import quat_from_matrix
from scp_wbc.sim.cameras import add_cameras
from scp_wbc.sim.surfaces import PlaneSurface, Surface
from scp_wbc.sim.task import TaskConfig
from scp_wbc.sim.tools import Part, ToolSpec, combine, tool_parts

SURFACE_BIT = 1
ROBOT_BIT = 2
TOOL_BIT = 4
HIDDEN_GROUP = 3
TOOL_BODY = "tool_body"
TOOL_SITE = "tool"
SURFACE_BODY = "surface"
SURFACE_GEOM = "surface_collision"
SURFACE_VISUAL = "surface_visual"
STAIN_TEXTURE = "stain_texture"


@dataclass
class PlantMismatch:
    """Differences between the plant and the controller's nominal model.

    ``mass_scale``: factor on every arm link's mass and inertia (e.g. 1.05 for +5 %), or a
    mapping link name -> factor; ``extra_tool_mass`` kg added to the tool at ``extra_tool_com``
    (flange frame, m), unknown to the controller.
    """

    mass_scale: float | dict[str, float] = 1.0
    extra_tool_mass: float = 0.0
    extra_tool_com: tuple[float, float, float] = (0.0, 0.0, 0.05)


@dataclass
class SceneInfo:
    """Names and ids of what the plant reads back from the compiled model."""

    arm_joints: list[str]
    tool_geoms: list[str] = field(default_factory=list)
    blade_end_geoms: tuple[str, str] | None = None
    compliance_joints: list[str] = field(default_factory=list)
    tilt_joints: list[str] = field(default_factory=list)
    robot_bodies: list[str] = field(default_factory=list)
    texture_size: tuple[int, int] = (256, 256)


def _compose(T: np.ndarray, pos, quat) -> tuple[np.ndarray, np.ndarray]:
    from scp_wbc.quaternion import quat_to_matrix

    A = np.eye(4)
    A[:3, :3] = quat_to_matrix(np.asarray(quat, float))
    A[:3, 3] = pos
    B = T @ A
    return B[:3, 3].copy(), quat_from_matrix(B[:3, :3])


def _set_coef(obj, attr: str, value: float) -> None:
    """Set a linear joint coefficient (``damping``/``stiffness``): a scalar in MuJoCo 3, the
    first of the polynomial coefficients in MuJoCo >= 3.4."""
    cur = getattr(obj, attr)
    if np.ndim(cur) == 0:
        setattr(obj, attr, float(value))
    else:
        new = np.zeros(len(cur))
        new[0] = value
        setattr(obj, attr, new)


def base_texture(task: TaskConfig, size: tuple[int, int] = (256, 256)) -> np.ndarray:
    """Clean-surface RGB image (H, W, 3) uint8 for a task: white board, grey free-form, glass."""
    h, w = size
    kind = task.surface.type
    colour = {"plane": (235, 235, 232), "bumps": (190, 195, 200), "windscreen": (120, 150, 170)}.get(kind, (200, 200, 200))
    img = np.empty((h, w, 3), np.uint8)
    img[:] = colour
    # a faint border so the surface extent is visible in the images
    b = max(1, h // 64)
    img[:b], img[-b:], img[:, :b], img[:, -b:] = 90, 90, 90, 90
    return img


def stain_texture_pixel_coords(surface: Surface, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Local (x, y) (m) of the centres of the stain texture's pixels, each (H, W).

    Pixel ``[i, j]`` covers local ``x = -a/2 + (j + 0.5) a / W`` and ``y = -b/2 + (i + 0.5) b / H``:
    columns run along local x, rows along local y (row 0 at ``y = -b/2``).
    """
    h, w = size
    a, b = surface.size
    xs = -a / 2 + (np.arange(w) + 0.5) * a / w
    ys = -b / 2 + (np.arange(h) + 0.5) * b / h
    X, Y = np.meshgrid(xs, ys)
    return X, Y


def _add_surface(spec: mujoco.MjSpec, surface: Surface, task: TaskConfig, texture_size: tuple[int, int],
                 hfield_resolution: float = 0.01, visual_resolution: float = 0.01) -> None:
    pos = surface.pose[:3, 3]
    quat = quat_from_matrix(surface.pose[:3, :3])
    body = spec.worldbody.add_body(name=SURFACE_BODY, pos=pos, quat=quat)
    friction = [task.tool.friction, 0.005, 0.0001]
    common = dict(contype=SURFACE_BIT, conaffinity=ROBOT_BIT | TOOL_BIT, group=HIDDEN_GROUP,
                  friction=friction, rgba=[0.5, 0.5, 0.5, 1.0])
    a, b = surface.size
    if isinstance(surface, PlaneSurface):
        body.add_geom(name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[a / 2, b / 2, 0.01],
                      pos=[0, 0, -0.01], **common)
    else:
        xs, ys = surface.grid(hfield_resolution)
        X, Y = np.meshgrid(xs, ys)  # rows along y (first row at -b/2), columns along x
        H = surface.height(X, Y)
        lo, hi = float(H.min()), float(H.max())
        span = max(hi - lo, 1e-4)
        hf = spec.add_hfield(name="surface_hfield", size=[a / 2, b / 2, span, 0.02],
                             nrow=len(ys), ncol=len(xs))
        hf.userdata = ((H - lo) / span).astype(np.float32).ravel().tolist()
        body.add_geom(name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="surface_hfield",
                      pos=[0, 0, lo], **common)
    # visual mesh with texture coordinates (u along local x, v along local y)
    xs, ys = surface.grid(visual_resolution)
    X, Y = np.meshgrid(xs, ys)
    verts_w, faces = surface.mesh(visual_resolution)
    verts = surface.to_local(verts_w)
    uv = np.stack([(X.ravel() + a / 2) / a, (Y.ravel() + b / 2) / b], axis=1)
    th, tw = texture_size
    tex = spec.add_texture(name=STAIN_TEXTURE, type=mujoco.mjtTexture.mjTEXTURE_2D, width=tw, height=th,
                           nchannel=3)
    tex.data = base_texture(task, texture_size).tobytes()
    mat = spec.add_material(name="surface_material", rgba=[1, 1, 1, 1], specular=0.2, shininess=0.3)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = STAIN_TEXTURE
    mesh = spec.add_mesh(name="surface_mesh")
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    mesh.uservert = verts.ravel().tolist()
    mesh.userface = faces.ravel().tolist()
    mesh.usertexcoord = uv.ravel().tolist()
    mesh.userfacetexcoord = faces.ravel().tolist()
    body.add_geom(name=SURFACE_VISUAL, type=mujoco.mjtGeom.mjGEOM_MESH, meshname="surface_mesh",
                  contype=0, conaffinity=0, group=0, material="surface_material", mass=0.0, density=0.0)
    # a visual support under horizontal-ish surfaces / a frame behind steep ones
    lo, _ = surface.height_range(0.02)
    body.add_geom(name="surface_support", type=mujoco.mjtGeom.mjGEOM_BOX, size=[a / 2 + 0.02, b / 2 + 0.02, 0.015],
                  pos=[0, 0, lo - 0.02], contype=0, conaffinity=0, group=1, rgba=[0.35, 0.3, 0.25, 1], density=0.0)


def _add_tool(spec: mujoco.MjSpec, flange: mujoco.MjsBody, tool: ToolSpec, mismatch: PlantMismatch,
              info: SceneInfo) -> None:
    parts = tool_parts(tool)
    rigid = parts["rigid"]
    if mismatch.extra_tool_mass > 0:
        rigid = rigid + [Part(mismatch.extra_tool_mass, np.asarray(mismatch.extra_tool_com, float), np.zeros(3))]
    r = combine(rigid)
    body = flange.add_body(name=TOOL_BODY, pos=[0, 0, 0], quat=[1, 0, 0, 0])
    body.explicitinertial = True
    body.mass = max(r.mass, 1e-6)
    body.ipos = r.com
    body.inertia = np.maximum(r.inertia_diag, 1e-9)
    L = tool.handle_length
    vis = dict(contype=0, conaffinity=0, group=1, density=0.0)
    col = dict(contype=TOOL_BIT, conaffinity=SURFACE_BIT, group=HIDDEN_GROUP, density=0.0,
               friction=[tool.friction, 0.005, 0.0001])
    if L > 0:
        body.add_geom(name="tool_handle", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[tool.handle_radius, L / 2, 0],
                      pos=[0, 0, L / 2], rgba=[0.2, 0.2, 0.22, 1], **vis)
    if tool.type == "sponge":
        s = tool.sponge
        body.add_geom(name="tool_plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[s.size[0] / 2, s.size[1] / 2, 0.002], pos=[0, 0, L - 0.002],
                      rgba=[0.15, 0.35, 0.8, 1], **vis)
        pad = body.add_body(name="sponge_pad", pos=[0, 0, 0])
        p = parts["moving"][0]
        pad.explicitinertial = True
        pad.mass, pad.ipos, pad.inertia = p.mass, p.com, np.maximum(p.inertia_diag, 1e-9)
        j = pad.add_joint(name="sponge_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                          range=[-s.travel, 0.0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          springref=s.preload / s.stiffness)
        if np.ndim(j.stiffness) > 0 and len(j.stiffness) >= 3:
            # polynomial stiffness f(x) = a x + b x^2 + c x^3 (force -f), x = q - springref
            j.stiffness = [s.stiffness, 0.0, s.stiffness_cubic] + [0.0] * (len(j.stiffness) - 3)
        else:  # linear spring with the same force at 10 mm of compression
            _set_coef(j, "stiffness", s.stiffness + s.stiffness_cubic * 1e-4)
        _set_coef(j, "damping", s.damping)
        j.solref_limit = [0.004, 1.0]
        joints = ["sponge_slide"]
        if s.tilt_stiffness > 0:
            # the foam lets the pad tilt to lie flat on the surface: rotational springs about the
            # face centre with the stiffness of a uniform foam layer (k * side^2 / 12)
            for axis, side, jname in (([1, 0, 0], s.size[1], "sponge_tilt_x"), ([0, 1, 0], s.size[0], "sponge_tilt_y")):
                k_rot = s.tilt_stiffness * (s.stiffness + s.stiffness_cubic * 1e-4) * side**2 / 12.0
                h = pad.add_joint(name=jname, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                                  pos=[0, 0, L + s.thickness], range=[-0.35, 0.35],
                                  limited=mujoco.mjtLimited.mjLIMITED_TRUE)
                _set_coef(h, "stiffness", k_rot)
                _set_coef(h, "damping", 2.0 * np.sqrt(k_rot * max(p.inertia_diag[:2].max(), 1e-6)) * 2.0)
                joints.append(jname)
        body_geom = pad.add_geom(name="sponge", type=mujoco.mjtGeom.mjGEOM_BOX,
                                 size=[s.size[0] / 2, s.size[1] / 2, s.thickness / 2],
                                 pos=[0, 0, L + s.thickness / 2], solref=list(s.solref), solimp=list(s.solimp),
                                 condim=3, **col)
        body_geom.group = 1
        body_geom.rgba = [0.95, 0.8, 0.2, 1]
        info.tool_geoms = ["sponge"]
        info.compliance_joints = ["sponge_slide"]
        info.tilt_joints = joints[1:]
    else:
        q = tool.squeegee
        rad = q.blade_width / 2
        holder_h = q.blade_height - 2 * rad
        body.add_geom(name="squeegee_holder", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[q.blade_length / 2, 1.5 * q.blade_width, holder_h / 2], pos=[0, 0, L + holder_h / 2],
                      rgba=[0.8, 0.1, 0.1, 1], **vis)
        seg = q.blade_length / q.segments
        k_seg = q.stiffness / q.segments
        names = []
        for k, p in enumerate(parts["moving"]):
            sb = body.add_body(name=f"blade_seg{k}", pos=[0, 0, 0])
            sb.explicitinertial = True
            sb.mass, sb.ipos, sb.inertia = p.mass, p.com, np.maximum(p.inertia_diag, 1e-9)
            j = sb.add_joint(name=f"blade_slide{k}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                             range=[-q.travel, 0.0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                             springref=q.preload / q.stiffness)
            _set_coef(j, "stiffness", k_seg)
            _set_coef(j, "damping", q.damping / q.segments)
            j.solref_limit = [0.004, 1.0]
            g = sb.add_geom(name=f"blade{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                            size=[rad, seg / 2 - rad, 0], pos=[p.com[0], 0, p.com[2]],
                            quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0], solref=list(q.solref), solimp=list(q.solimp),
                            condim=3, **col)
            g.group = 1
            g.rgba = [0.1, 0.1, 0.1, 1]
            names.append(f"blade{k}")
            info.compliance_joints.append(f"blade_slide{k}")
        info.tool_geoms = names
        info.blade_end_geoms = (names[0], names[-1])
    body.add_site(name=TOOL_SITE, pos=[0, 0, tool.length], size=[0.004, 0, 0], rgba=[0, 1, 0, 1], group=4)


def build_spec(robot, task: TaskConfig, surface: Surface, *, dt: float = 1e-3,
               mismatch: PlantMismatch | None = None,
               texture_size: tuple[int, int] = (256, 256)) -> tuple[mujoco.MjSpec, SceneInfo]:
    """The scene as an ``MjSpec`` (not compiled) and the names the plant needs.

    Args:
        robot: :class:`scp_wbc.robot.RobotModel`; its ``urdf_path`` is the robot loaded here.
        task: task config (tool, cameras); ``surface``: the task surface in the world.
        dt: time step s; ``mismatch``: plant-side model differences.
    """
    mismatch = mismatch or PlantMismatch()
    spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
    spec.compiler.fusestatic = False
    spec.compiler.discardvisual = False
    spec.modelname = f"{robot.name}_{task.name}"
    spec.option.timestep = dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.visual.quality.shadowsize = 0
    spec.visual.global_.offwidth = max(640, task.cameras.size[1])
    spec.visual.global_.offheight = max(480, task.cameras.size[0])
    info = SceneInfo(arm_joints=list(robot.joint_names), texture_size=texture_size)

    # the base pose: the URDF's root bodies are moved by world <- base
    for b in list(spec.worldbody.bodies):
        b.pos, b.quat = _compose(robot.base_pose, b.pos, b.quat)

    # robot geoms: collide with the surface only; arm joints: limits, damping, friction
    for b in spec.bodies:
        if b.name == "world":
            continue
        info.robot_bodies.append(b.name)
    for g in spec.geoms:
        if g.contype or g.conaffinity:
            g.contype, g.conaffinity = ROBOT_BIT, SURFACE_BIT
    scale = mismatch.mass_scale
    for name in robot.joint_names:
        j = spec.joint(name)
        i = robot.joint_names.index(name)
        _set_coef(j, "damping", float(robot.damping[i]))
        j.frictionloss = float(robot.friction[i])
        j.armature = float(robot.model.armature[i])
        j.range = [float(robot.q_min[i]), float(robot.q_max[i])]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        body = j.parent
        f = scale.get(body.name, 1.0) if isinstance(scale, dict) else float(scale)
        if f != 1.0:
            body.mass = body.mass * f
            body.inertia = np.asarray(body.inertia) * f
            if np.any(np.asarray(body.fullinertia)):
                body.fullinertia = np.asarray(body.fullinertia) * f
        a = spec.add_actuator(name=f"motor_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_motor()
        a.gear = [1, 0, 0, 0, 0, 0]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-float(robot.tau_max[i]), float(robot.tau_max[i])]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    flange = spec.body(robot.flange_frame)
    if flange is None:
        raise ValueError(f"robot '{robot.name}': flange frame '{robot.flange_frame}' is not a body of the MuJoCo model")
    _add_tool(spec, flange, task.tool, mismatch, info)
    _add_surface(spec, surface, task, texture_size)
    add_cameras(spec, flange, surface, task)

    spec.worldbody.add_light(name="key", pos=[0.2, -0.4, 2.5], dir=[0.1, 0.2, -1.0],
                             diffuse=[0.7, 0.7, 0.7], specular=[0.2, 0.2, 0.2], castshadow=False)
    spec.worldbody.add_light(name="fill", pos=[1.5, 1.0, 1.5], dir=[-1.0, -0.6, -0.8],
                             diffuse=[0.35, 0.35, 0.35], castshadow=False)
    spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                 builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64, height=64,
                                 rgb1=[0.55, 0.55, 0.58], rgb2=[0.45, 0.45, 0.48])
    fm = spec.add_material(name="floor_mat", texrepeat=[8, 8])
    fm.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], contype=0,
                            conaffinity=0, material="floor_mat", group=0)
    return spec, info
