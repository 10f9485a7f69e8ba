"""The MuJoCo scene: iCub (icub-models ``iCubGazeboV2_5``) at a table with two objects.

The scene frame is the world frame of the MuJoCo model: z up, x from the robot
towards the actor, y to the actor's right, metres. The robot's root link sits
behind the objects' midpoint, turned 180° about z, so the iCub URDF root frame
(x backward, y to the robot's right) is the robot's own frame of the game
(x' = −x, y' = −y). LO (y < 0, the actor's left) is on the robot's right.

Built once per layout from the installed icub-models URDF (nothing copied into
the repository): the mesh paths are made absolute, the leg joints are made
fixed (the legs stand still and fuse into the world body), and MjSpec adds the
table, the objects on their stands, eyes with hinged lids, cameras, lights and
the actuators. The compiled model is cached in-process and, as an MJB file
keyed by the icub-models and MuJoCo versions and the layout, in a user cache
directory (:func:`server.paths.cache_dir`: ``$CLP_CACHE_DIR`` or
``$XDG_CACHE_HOME/clp-game``; set ``CLP_CACHE_DIR=off`` to disable it).

Contacts: only the arms (upper arm to hand) collide, and only with the table,
so robot–robot and robot–prop contacts never destabilise the simulation while
arm–table penetration stays measurable. The objects and stands are static
props the hand may pass through.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import logging
import os
import xml.etree.ElementTree as ET
from dataclasses import astuple, dataclass
from pathlib import Path

import icub_models
import mujoco
import numpy as np
from numpy.typing import NDArray

from server.paths import cache_dir

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)

ICUB_MODEL = "iCubGazeboV2_5"
#: Bump when the scene construction changes: it invalidates the MJB cache.
SCENE_VERSION = 7

SIDES: tuple[str, str] = ("left", "right")
_PREFIX = {"left": "l", "right": "r"}

TORSO_JOINTS: tuple[str, ...] = ("torso_pitch", "torso_roll", "torso_yaw")
NECK_JOINTS: tuple[str, ...] = ("neck_pitch", "neck_roll", "neck_yaw")
_ARM = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow",
    "wrist_prosup",
    "wrist_pitch",
    "wrist_yaw",
)
_LEG = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
LEG_JOINTS: tuple[str, ...] = tuple(f"{p}_{j}" for p in "rl" for j in _LEG)


def arm_joints(side: str) -> tuple[str, ...]:
    """The seven arm joints of ``side`` ("left" or "right"), shoulder to wrist."""
    return tuple(f"{_PREFIX[side]}_{j}" for j in _ARM)


#: Joints driven by position actuators, in actuator order.
ROBOT_JOINTS: tuple[str, ...] = (
    TORSO_JOINTS + NECK_JOINTS + arm_joints("right") + arm_joints("left")
)
#: Eyelid hinges (0 open, ``LID_CLOSED`` closed), actuated after the robot joints.
LID_JOINTS: tuple[str, str] = ("l_eyelid", "r_eyelid")
LID_CLOSED = float(np.deg2rad(125.0))
"""Eyelid angle (rad) that covers the eye: the lid dome swings from the top-back
of the eyeball over its front."""
_LID_OPEN_ELEVATION = float(np.deg2rad(120.0))

#: The hand point of each arm: iKin's end-effector frame (palm), as a site.
HAND_FRAMES = {"left": "l_hand_dh_frame", "right": "r_hand_dh_frame"}
HAND_SITES = {"left": "l_hand_point", "right": "r_hand_point"}
#: Bodies whose collision meshes touch the table.
ARM_BODIES: frozenset[str] = frozenset(
    f"{p}_{b}" for p in "rl" for b in ("shoulder_3", "elbow_1", "forearm", "wrist_1", "hand")
)

#: Rest posture (rad); joints not listed rest at 0. Hands ~21 cm in front of
#: the pelvis, forearms level, well inside every joint limit.
REST_POSTURE: dict[str, float] = {
    **{
        f"{p}_{j}": float(np.deg2rad(v))
        for p in "rl"
        for j, v in zip(_ARM, (0.0, 25.0, 25.0, 75.0, 0.0, 0.0, 0.0), strict=True)
    },
    "neck_pitch": float(np.deg2rad(-25.0)),
}

OBJECT_NAMES: tuple[str, str] = ("LO", "RO")

# Contact classes: the table/floor (static) against the arms; nothing else collides.
_STATIC_BIT = 1

# Eyes in the head link's frame (+z out of the face, +y up, +x robot's left).
_EYE_CENTRES = {"l": (0.031, 0.108, 0.068), "r": (-0.031, 0.108, 0.068)}
_EYE_RADIUS = 0.0135


@dataclass(frozen=True)
class SceneLayout:
    """Where things are, in the scene frame (metres)."""

    left_object: tuple[float, float, float] = (0.0, -0.15, 0.0)
    """Centre of LO (the actor's left object)."""
    right_object: tuple[float, float, float] = (0.0, 0.15, 0.0)
    """Centre of RO (the actor's right object)."""
    object_size: float = 0.05
    """Edge of the cubic objects."""
    stand_height: float = 0.22
    """Height of the lower object's centre above the table top: leaves room for
    the hand below the object (bottom reach) without touching the table."""
    robot_offset: tuple[float, float, float] = (-0.32, 0.0, -0.05)
    """The robot's root link relative to the objects' midpoint: 32 cm behind
    it, 5 cm below (the workspace where all eight goals keep ≥ 15° of joint
    range, measured by IK over candidate placements)."""

    def __post_init__(self) -> None:
        for name in ("left_object", "right_object", "robot_offset"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} must have 3 coordinates, got {getattr(self, name)}")
        if not 0 < self.object_size < 0.2:
            raise ValueError(f"object_size must be in (0, 0.2), got {self.object_size}")
        if not self.stand_height > self.object_size:
            raise ValueError(
                f"stand_height must exceed object_size, got {self.stand_height} "
                f"<= {self.object_size}"
            )
        if not self.left_object[1] < self.right_object[1]:
            raise ValueError(
                "left_object must be on the actor's left (smaller y) of right_object, "
                f"got y = {self.left_object[1]} and {self.right_object[1]}"
            )

    @classmethod
    def from_objects(cls, left_object: Array, right_object: Array, **kwargs: float) -> SceneLayout:
        """A layout for LO and RO at the given scene positions, shape (3,)."""
        return cls(
            left_object=tuple(float(c) for c in left_object),  # type: ignore[arg-type]
            right_object=tuple(float(c) for c in right_object),  # type: ignore[arg-type]
            **kwargs,  # type: ignore[arg-type]
        )

    def object_position(self, name: str) -> Array:
        """Centre of ``name`` ("LO" or "RO"), shape (3,)."""
        if name == "LO":
            return np.asarray(self.left_object, dtype=float)
        if name == "RO":
            return np.asarray(self.right_object, dtype=float)
        raise ValueError(f"object must be one of {OBJECT_NAMES}, got {name!r}")

    @property
    def midpoint(self) -> Array:
        """The objects' midpoint, shape (3,)."""
        return 0.5 * (self.object_position("LO") + self.object_position("RO"))

    @property
    def root_position(self) -> Array:
        """Position of the robot's root link in the scene, shape (3,)."""
        return self.midpoint + np.asarray(self.robot_offset, dtype=float)

    @property
    def table_height(self) -> float:
        """z of the table top."""
        return min(self.left_object[2], self.right_object[2]) - self.stand_height


#: Rotation of the robot's root (= the robot's own frame) in the scene: 180° about z.
ROOT_QUAT = np.array([0.0, 0.0, 0.0, 1.0])
#: Height of the feet's soles below the root link (from the URDF's r_sole frame).
_SOLE_DEPTH = 0.619


def icub_share_dir() -> Path:
    """The folder that ``package://`` mesh URIs resolve against."""
    return Path(icub_models.get_models_path()).parent.parent


def icub_urdf_text(*, absolute_meshes: bool = True) -> str:
    """The iCub URDF with the leg joints fixed (and absolute mesh paths).

    MuJoCo and Pinocchio both load this text, so their joints agree by name.
    """
    root = ET.parse(icub_models.get_model_file(ICUB_MODEL)).getroot()
    legs = set(LEG_JOINTS)
    for joint in root.iter("joint"):
        if joint.get("name") in legs:
            joint.set("type", "fixed")
            for tag in ("limit", "axis"):
                for child in joint.findall(tag):
                    joint.remove(child)
    if absolute_meshes:
        share = str(icub_share_dir())
        for mesh in root.iter("mesh"):
            uri = mesh.get("filename", "")
            if uri.startswith("package://"):
                mesh.set("filename", f"{share}/{uri.removeprefix('package://')}")
    return ET.tostring(root, encoding="unicode")


def _look_at_quat(eye: Array, target: Array) -> Array:
    """Quaternion (wxyz) of a camera at ``eye`` looking at ``target``, z up."""
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, back]).ravel())
    return quat


def _add_eyes(spec: mujoco.MjSpec) -> None:
    """Eyeballs with pupils and a hinged lid each, in the head link."""
    head = spec.body("head")
    dome = spec.add_mesh(name="eyelid")
    dome.make_hemisphere(10)
    dome.scale = [_EYE_RADIUS + 0.0009] * 3
    white, black = [0.97, 0.97, 0.95, 1.0], [0.05, 0.05, 0.08, 1.0]
    lid_rgba = [0.93, 0.78, 0.64, 1.0]
    for p, centre in _EYE_CENTRES.items():
        c = np.asarray(centre)
        head.add_geom(
            name=f"{p}_eyeball",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[_EYE_RADIUS, 0, 0],
            pos=c,
            rgba=white,
            contype=0,
            conaffinity=0,
            group=1,
            mass=0,
        )
        head.add_geom(
            name=f"{p}_pupil",
            type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            size=[0.0055, 0.0055, 0.0015],
            pos=c + np.array([0.0, 0.0, _EYE_RADIUS - 0.0008]),
            rgba=black,
            contype=0,
            conaffinity=0,
            group=1,
            mass=0,
        )
        lid = head.add_body(name=f"{p}_eyelid", pos=c)
        lid.explicitinertial = True
        lid.mass = 1e-3
        lid.inertia = [1e-7, 1e-7, 1e-7]
        lid.gravcomp = 1
        lid.add_joint(
            name=f"{p}_eyelid",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[1.0, 0.0, 0.0],
            range=[0.0, LID_CLOSED],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=2e-6,
            damping=1e-5,
        )
        # A dome just outside the eyeball. Open, its pole points 120° up from the
        # line of sight (back into the socket), so its rim crosses the eye 30°
        # above the pupil, like a relaxed upper lid; the hinge turns it forward
        # until the dome covers the front of the eye.
        lid.add_geom(
            name=f"{p}_lid",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="eyelid",
            quat=[np.cos(-_LID_OPEN_ELEVATION / 2), np.sin(-_LID_OPEN_ELEVATION / 2), 0, 0],
            rgba=lid_rgba,
            contype=0,
            conaffinity=0,
            group=1,
            mass=0,
        )


def _add_props(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    """Floor, table, the objects on their stands, the actor's wrist marker."""
    world = spec.worldbody
    mid = layout.midpoint
    top = layout.table_height
    floor_z = layout.root_position[2] - _SOLE_DEPTH
    spec.add_texture(
        name="skybox",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.75, 0.82, 0.9],
        rgb2=[0.25, 0.3, 0.38],
        width=256,
        height=256,
    )
    spec.add_texture(
        name="floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.42, 0.44, 0.47],
        rgb2=[0.36, 0.38, 0.41],
        width=256,
        height=256,
    )
    floor_mat = spec.add_material(name="floor", texrepeat=[6, 6], reflectance=0.05)
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor"
    static = {"contype": _STATIC_BIT, "conaffinity": 0, "group": 2}
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        pos=[mid[0], mid[1], floor_z],
        material="floor",
        **static,
    )
    # The table: its near edge 20 cm in front of the objects (≥ 5 cm from the
    # robot's belly), far edge on the actor's side.
    near, far, half_width, thickness = mid[0] - 0.2, mid[0] + 0.45, 0.5, 0.03
    wood = [0.62, 0.45, 0.3, 1.0]
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[(far - near) / 2, half_width, thickness / 2],
        pos=[(far + near) / 2, mid[1], top - thickness / 2],
        rgba=wood,
        **static,
    )
    leg_height = top - thickness - floor_z
    for i, (x, y) in enumerate(
        [(near + 0.04, -1), (near + 0.04, 1), (far - 0.04, -1), (far - 0.04, 1)]
    ):
        world.add_geom(
            name=f"table_leg_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.02, 0.02, leg_height / 2],
            pos=[x, mid[1] + y * (half_width - 0.04), floor_z + leg_height / 2],
            rgba=[0.5, 0.36, 0.24, 1.0],
            contype=0,
            conaffinity=0,
            group=2,
        )
    colours = {"LO": [0.15, 0.35, 0.85, 1.0], "RO": [0.85, 0.2, 0.15, 1.0]}
    half = layout.object_size / 2
    metal = [0.6, 0.6, 0.63, 1.0]
    prop = {"contype": 0, "conaffinity": 0, "group": 2}
    for name in OBJECT_NAMES:
        centre = layout.object_position(name)
        # Mocap: stays a body (not fused into the world) and can be moved at run time.
        body = world.add_body(name=name, pos=centre, mocap=True)
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[half, half, half],
            rgba=colours[name],
            **prop,
        )
        body.add_site(name=f"{name}_centre", size=[0.004, 0, 0], rgba=[1, 1, 1, 0])
        # The stand holds the object from the actor's side (+x): a post and a
        # short arm, so the left, right, top and bottom of it are all free.
        post_x, rod = half + 0.035, 0.004
        rise = centre[2] - top
        body.add_geom(
            name=f"{name}_post",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[rod, rise / 2, 0],
            pos=[post_x, 0.0, -rise / 2],
            rgba=metal,
            **prop,
        )
        body.add_geom(
            name=f"{name}_arm",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[half, 0.0, 0.0, post_x, 0.0, 0.0],
            size=[rod, 0, 0],
            rgba=metal,
            **prop,
        )
        body.add_geom(
            name=f"{name}_foot",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.03, 0.003, 0],
            pos=[post_x, 0.0, -rise + 0.003],
            rgba=metal,
            **prop,
        )
    wrist = world.add_body(name="actor_wrist", mocap=True, pos=mid + np.array([0.45, 0.0, 0.1]))
    wrist.add_geom(
        name="actor_wrist",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.02, 0, 0],
        rgba=[0.95, 0.75, 0.6, 1.0],
        **prop,
    )


def _add_cameras_and_lights(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    mid = layout.midpoint
    root = layout.root_position
    world = spec.worldbody
    views = {
        "overview": (mid + np.array([0.55, -0.95, 0.55]), mid + np.array([-0.12, 0.0, 0.02])),
        "actor": (mid + np.array([0.95, 0.0, 0.38]), root + np.array([0.05, 0.0, 0.12])),
        "side": (mid + np.array([-0.12, -1.2, 0.2]), mid + np.array([-0.12, 0.0, 0.0])),
    }
    for name, (eye, target) in views.items():
        world.add_camera(name=name, pos=eye, quat=_look_at_quat(eye, target), fovy=45.0)
    # A close-up of the face, fixed to the head: looking along the head's −z.
    spec.body("head").add_camera(name="face", pos=[0.0, 0.1, 0.068 + 0.22], fovy=32.0)
    world.add_light(
        name="key",
        pos=mid + np.array([0.6, -0.6, 1.6]),
        dir=-np.array([0.6, -0.6, 1.6]) / np.linalg.norm([0.6, -0.6, 1.6]),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.65, 0.65, 0.65],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    world.add_light(
        name="fill",
        pos=root + np.array([1.2, 0.0, 0.8]),
        dir=[-0.83, 0.0, -0.55],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.35, 0.35, 0.35],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )


def build_spec(layout: SceneLayout) -> mujoco.MjSpec:
    """The scene as an MjSpec (uncompiled; servo gains are set after compiling)."""
    text = icub_urdf_text(absolute_meshes=True).replace(
        '<robot name="iCub">',
        '<robot name="iCub"><mujoco><compiler discardvisual="false" '
        'balanceinertia="true" fusestatic="true"/></mujoco>',
        1,
    )
    spec = mujoco.MjSpec.from_string(text)
    spec.modelname = "icub_clp_game"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1600
    spec.visual.global_.offheight = 1200
    spec.visual.quality.shadowsize = 2048
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    root = spec.body("root_link")
    root.pos = layout.root_position
    root.quat = ROOT_QUAT
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1
    for geom in list(spec.geoms):
        if geom.group == 1:  # visual mesh
            continue
        if geom.parent.name in ARM_BODIES:
            geom.contype, geom.conaffinity = 0, _STATIC_BIT
        else:
            spec.delete(geom)
    for side in SIDES:
        spec.body(HAND_FRAMES[side]).add_site(
            name=HAND_SITES[side], size=[0.008, 0, 0], rgba=[1.0, 0.9, 0.1, 0.0]
        )
    _add_eyes(spec)
    _add_props(spec, layout)
    _add_cameras_and_lights(spec, layout)
    for name in (*ROBOT_JOINTS, *LID_JOINTS):
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=1.0, kv=0.0)
    return spec


SERVO_BANDWIDTH = 50.0
"""ω (rad/s) of the joint servos: kp = I ω², kv = 2 I ω (critically damped), with I
the joint-space inertia at the rest posture (the URDF's placeholder link inertias
make I differ by two orders of magnitude between torso and wrist)."""
LID_BANDWIDTH = 90.0
"""ω (rad/s) of the eyelid servos: a lid closes in ~40 ms."""


def rest_qpos(model: mujoco.MjModel) -> Array:
    """qpos of the rest posture, shape (nq,)."""
    qpos = model.qpos0.copy()
    for name, value in REST_POSTURE.items():
        qpos[model.joint(name).qposadr[0]] = value
    return qpos


def _tune_servos(model: mujoco.MjModel) -> None:
    """Set kp, kv of every position actuator from the joint inertia at rest."""
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model)
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    for i in range(model.nu):
        dof = model.jnt_dofadr[model.actuator_trnid[i, 0]]
        omega = LID_BANDWIDTH if model.actuator(i).name in LID_JOINTS else SERVO_BANDWIDTH
        kp = inertia[dof, dof] * omega**2
        kv = 2.0 * inertia[dof, dof] * omega
        model.actuator_gainprm[i, 0] = kp
        model.actuator_biasprm[i, :3] = (0.0, -kp, -kv)


def compile_scene(layout: SceneLayout) -> mujoco.MjModel:
    """Build and compile the scene (about 0.5 s), with tuned servos."""
    model = build_spec(layout).compile()
    _tune_servos(model)
    return model


def _cache_key(layout: SceneLayout) -> str:
    parts = (
        importlib.metadata.version("icub-models"),
        mujoco.__version__,
        SCENE_VERSION,
        astuple(layout),
    )
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=8)
def scene_model(layout: SceneLayout = SceneLayout()) -> mujoco.MjModel:
    """The compiled scene for ``layout``, shared within the process: do not mutate it.

    Loaded from the MJB cache when present, else compiled and written there.
    """
    folder = cache_dir()
    path = None if folder is None else folder / f"scene-{_cache_key(layout)}.mjb"
    if path is not None and path.is_file():
        try:
            return mujoco.MjModel.from_binary_path(str(path))
        except Exception:  # a truncated or foreign file: rebuild it
            logger.warning("ignoring unreadable scene cache %s", path)
    model = compile_scene(layout)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            mujoco.mj_saveModel(model, str(tmp), None)
            tmp.replace(path)
        except OSError as exc:
            logger.warning("could not write scene cache %s: %s", path, exc)
    return model
