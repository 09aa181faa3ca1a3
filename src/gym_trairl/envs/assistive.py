"""Assistive robot-arm tasks on MuJoCo: feeding, scratching an itch, and helping to drink.

The paper's third domain (Section 5.2, appendix "Comprehensive Experiments") is Assistive
Gym, which runs on PyBullet and gym 0.21. This module builds the same family natively on
MuJoCo and Gymnasium with the Franka Panda arm that ``gymnasium-robotics`` ships (its
``kitchen_franka/franka_assets``): a seated person made of simple geoms, a tool in the
robot's hand, one observation layout for every task.
"""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco import MujocoEnv

#: The arm's seven joints, in action and observation order.
ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
#: Named joints that a task can disable (index into the action).
WRIST_JOINT = 5  # panda0_joint6: the wrist's flexion
ELBOW_JOINT = 3  # panda0_joint4: the elbow
TASK_KINDS = ("feeding", "scratch_itch", "drinking")

#: Start pose of the arm: the hand points forward (+x), towards the person.
HOME_QPOS = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: Per-task start poses. Scratch itch starts with the hand over the forearm, the tool tip
#: about 0.25 m from the itch (as the spoon starts near the mouth). Drinking starts with the
#: cup upright, its rim about 0.10 m in front of and 0.14 m above the mouth, and the elbow
#: (joint 4) at -2.0 rad, from where the ``ElbowDisabled`` tasks, whose elbow stays locked
#: near it, can still bring the cup to the mouth (``scripts/assistive_diagnostics.py``
#: measures the reachable distance; docs/assistive_experts.md has the figures).
TASK_HOME_QPOS = {
    "scratch_itch": np.array([0.15, -0.2, 0.2, -2.05, 0.0, 1.6, 0.8]),
    "drinking": np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.785]),
}
HOME_NOISE = 0.1  # each joint starts at its home + U(-0.1, 0.1) rad
ACTION_SCALE = 0.05  # rad of position-target change per step at |action| = 1
FRAME_SKIP = 10  # 10 x 2 ms: 50 control steps per second
EPISODE_STEPS = 200

#: Tremor (the ``Tremor`` tasks): the mouth (feeding, drinking) or the forearm (scratch
#: itch) moves by ``amplitude * (0, sin(2 pi f t + phi_y), sin(2 pi 1.3 f t + phi_z))``
#: plus noise ``n_t``; t is the episode time in seconds and the phases are drawn uniformly
#: at reset. The noise is an Ornstein-Uhlenbeck process per axis, stationary N(0, noise^2)
#: with correlation time ``TREMOR_NOISE_TIME``: ``n_{t+dt} = c n_t + sqrt(1 - c^2) noise
#: eps`` with ``c = exp(-dt / TREMOR_NOISE_TIME)``, ``eps ~ N(0, 1)``, and ``n_0`` drawn from
#: the stationary law. Why smooth noise: with white noise (a fresh 3 mm draw every 20 ms
#: step) the person's body jerks at ~0.2 m/s, and the scripted controller at the itch pushes
#: above the 10 N force limit in 12.6% of its steps, against 7.0% with this noise and 2.2%
#: without noise (``scripts/assistive_diagnostics.py``, 12 seeds).
TREMOR_AMPLITUDE = {"feeding": 0.03, "drinking": 0.03, "scratch_itch": 0.02}
TREMOR_FREQUENCY = 1.0  # Hz
TREMOR_NOISE = 0.003  # m, stationary standard deviation per axis
TREMOR_NOISE_TIME = 0.2  # s

#: Reward constants (see the class docstring for the formulas).
ACTION_WEIGHT = 0.01
MOUTH_RADIUS = 0.03  # feeding: the spoon is "in the mouth" within this distance
FEEDING_BONUS = 1.0
DRINK_RADIUS = 0.04
DRINK_MAX_TILT = 0.3  # rad
DRINK_TILT_WEIGHT = 0.5
DRINK_BONUS = 1.0
#: ``scripted_reach_action`` aims the cup this far from the mouth (in front of the face).
DRINK_APPROACH = np.array([-0.03, 0.0, 0.0])
ITCH_RADIUS = 0.04
SCRATCH_FORCE_RANGE = (0.5, 10.0)  # N: comfortable
SCRATCH_MIN_SPEED = 0.05  # m/s along the skin
SCRATCH_REWARD = 0.5
SCRATCH_FORCE_PENALTY = 0.5

#: The rendering camera: beside the person, seeing the face, the arm and the tool.
DEFAULT_CAMERA = {
    "distance": 1.9,
    "azimuth": -60.0,
    "elevation": -20.0,
    "lookat": np.array([0.6, 0.1, 0.95]),
}

#: Observation layout, the same for every task (see the class docstring).
OBS_SIZE = 25

_HEAD = np.array([0.83, 0.0, 1.22])  # the person's head centre, facing -x
_MOUTH_OFFSET = np.array([-0.1, 0.0, -0.03])  # the mouth site, just in front of the face
_FOREARM = (np.array([0.95, 0.28, 0.85]), np.array([0.66, 0.28, 0.85]))  # elbow -> wrist
_FOREARM_RADIUS = 0.035
TARGET_NOISE = 0.03  # the head (or the itch's forearm) is offset by U(-0.03, 0.03) per axis
#: The ``-v1`` tasks' placement of the robot relative to the person, per task: the robot's
#: base (with its pedestal) is offset by ``U(-n, n)`` per axis (x towards the person, y
#: sideways, z up; m) at every reset, so the mouth or the itch lies somewhere else in the
#: robot's frame in every episode, as Assistive Gym places its robot anew per episode. A
#: reward learned from demonstrations then has to follow the tool-to-target vector: with
#: the base fixed (``-v0``) the tool's position and the joint angles tell where the goal is
#: as well, and rewards learned on the feeding sources sent the scratching tool to where the
#: spoon feeds (``benchmarks/results/analysis/assistive-reward-probe.md``). Drinking's is
#: half as wide: with the elbow locked (``DrinkingElbowDisabled``) the scripted reach got
#: the cup within the goal radius in 46% of 24 seeded episodes at +-0.1 m, 92% at +-0.05 m;
#: feeding and scratch itch, with or without their wrist, in 100% at +-0.1 m.
PLACEMENT_NOISE_V1 = {
    "feeding": (0.1, 0.1, 0.05),
    "scratch_itch": (0.1, 0.1, 0.05),
    "drinking": (0.05, 0.05, 0.025),
}
#: The ``-v2`` tasks' placement, feeding and scratch itch only: ``U(-n, n)`` as for ``-v1``
#: but twice as wide, so the goal's place in the robot's frame spans a box (0.4 x 0.4 x 0.2
#: m) on the scale of the 0.36 m between where the spoon feeds and the itch: at +-10 cm
#: (``-v1``) a reward learned on the feeding sources still sent the scratching tool to where
#: the spoon feeds. Reachable: the scripted reach got the tool within the goal radius in 12
#: of 12 seeded episodes of each of the eight ``-v2`` tasks (Feeding-Static: 10 of 12 at
#: 1.5x these widths; ``python scripts/assistive_diagnostics.py --checks placement``).
#: Drinking has no ``-v2``: with the elbow locked it reaches the mouth only within about
#: +-5 cm.
PLACEMENT_NOISE_V2 = {
    "feeding": (0.2, 0.2, 0.1),
    "scratch_itch": (0.2, 0.2, 0.1),
}


def _placement_noise(value) -> np.ndarray | None:
    """``value`` as (x, y, z) noise widths, or None when it is not 1 or 3 finite floats >= 0."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if array.shape not in ((), (3,)) or not np.all(np.isfinite(array)) or np.any(array < 0):
        return None
    return np.broadcast_to(array, (3,)).copy()


def franka_assets_dir() -> Path:
    """The Franka Panda model shipped by gymnasium-robotics (found without importing it)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(
            "the assistive tasks need the Franka Panda model of gymnasium-robotics: "
            "pip install gymnasium-robotics"
        )
    path = Path(spec.submodule_search_locations[0]) / "envs/assets/kitchen_franka/franka_assets"
    if not (path / "chain.xml").exists():
        raise FileNotFoundError(f"expected the Franka Panda model at {path}, found no chain.xml")
    return path


def _include_body(path: Path) -> str:
    text = re.sub(r"<!--.*?-->", "", path.read_text(), flags=re.S)
    match = re.search(r"<mujocoinclude>(.*)</mujocoinclude>", text, flags=re.S)
    if match is None:
        raise ValueError(f"{path}: expected a <mujocoinclude> file")
    return match.group(1)


def _vec(v) -> str:
    return " ".join(f"{x:.4f}" for x in v)


_TOOLS = {
    # The tool's frame: z out of the hand (towards the person at HOME_QPOS), x up there.
    "feeding": """
        <geom name="tool_handle" type="capsule" fromto="0 0 0.19 0 0 0.30" size="0.008"
              class="tool" rgba="0.75 0.75 0.8 1"/>
        <geom name="tool_head" type="ellipsoid" pos="0 0 0.32" size="0.012 0.018 0.025"
              class="tool" rgba="0.75 0.75 0.8 1"/>
        <site name="tool_tip" pos="0 0 0.33" size="0.006" rgba="1 0 0 1"/>""",
    "scratch_itch": """
        <geom name="tool_handle" type="capsule" fromto="0 0 0.19 0 0 0.31" size="0.008"
              class="tool" rgba="0.55 0.35 0.2 1"/>
        <geom name="tool_head" type="sphere" pos="0 0 0.32" size="0.012" class="tool"
              rgba="0.55 0.35 0.2 1"/>
        <site name="tool_tip" pos="0 0 0.332" size="0.006" rgba="1 0 0 1"/>""",
    "drinking": """
        <geom name="tool_handle" type="capsule" fromto="0 0 0.19 0 0 0.24" size="0.008"
              class="tool" rgba="0.3 0.5 0.9 1"/>
        <geom name="tool_head" type="cylinder" pos="0 0 0.28" size="0.035 0.05"
              euler="0 1.5708 0" class="tool" rgba="0.3 0.5 0.9 0.8"/>
        <site name="tool_tip" pos="0.05 0 0.28" size="0.006" rgba="1 0 0 1"/>
        <site name="cup_axis" pos="0 0 0.28" size="0.004" euler="0 1.5708 0"/>""",
}


@cache
def scene_xml(task: str) -> str:
    """The MuJoCo scene of ``task``: the arm on a pedestal, the seated person, the tool."""
    root = franka_assets_dir()
    assets = _include_body(root / "assets.xml").replace(
        'meshdir="franka_assets/meshes"', f'meshdir="{root / "meshes"}"'
    )
    # Gravity compensation on the arm's links: its position servos then hold any pose
    # without sagging, so an action of zero keeps the arm still.
    chain = _include_body(root / "chain.xml").replace(
        '<body name="panda0_', '<body gravcomp="1" name="panda0_'
    )
    # The tool rides on the hand: inserted next to the end-effector site of link 7.
    tool = f'<body name="tool" pos="0 0 0" euler="0 0 -1.570796">{_TOOLS[task]}\n</body>'
    chain = chain.replace("<site name='end_effector'", tool + "\n<site name='end_effector'", 1)
    elbow, wrist = _FOREARM
    head_mocap = task in ("feeding", "drinking")
    arm_mocap = task == "scratch_itch"
    head = f"""
        <body name="head" pos="{_vec(_HEAD)}" mocap="{str(head_mocap).lower()}">
            <geom name="head" type="sphere" size="0.09" class="person"/>
            <site name="mouth" pos="{_vec(_MOUTH_OFFSET)}" size="0.012" rgba="0.8 0.1 0.1 1"/>
        </body>"""
    arm = f"""
        <body name="forearm" pos="{_vec(wrist)}" mocap="{str(arm_mocap).lower()}">
            <geom name="forearm" type="capsule" fromto="0 0 0 {_vec(elbow - wrist)}"
                  size="{_FOREARM_RADIUS}" class="person"/>
            <site name="itch" pos="{_vec((elbow - wrist) * 0.5 + [0, 0, _FOREARM_RADIUS])}"
                  size="0.01" rgba="0.9 0.2 0.6 1"/>
        </body>"""
    return f"""<mujoco model="trairl_assistive_{task}">
{assets}
    <default>
        <default class="person">
            <geom contype="2" conaffinity="3" rgba="0.87 0.72 0.6 1" solref="0.01 1"/>
        </default>
        <default class="tool">
            <geom contype="2" conaffinity="2" friction="0.5 0.005 0.0001" mass="0.05"/>
        </default>
        <default class="furniture">
            <geom contype="0" conaffinity="0" rgba="0.35 0.35 0.4 1"/>
        </default>
    </default>
    <visual><global offwidth="640" offheight="480"/></visual>
    <worldbody>
        <light pos="0.5 -1 3" dir="0 0.3 -1" diffuse="0.8 0.8 0.8"/>
        <light pos="1.5 1 3" dir="-0.3 -0.3 -1" diffuse="0.5 0.5 0.5"/>
        <geom name="floor" type="plane" size="3 3 0.1" rgba="0.82 0.82 0.8 1"/>
        <geom name="pedestal" type="box" pos="0 0 0.25" size="0.15 0.15 0.25" class="furniture"/>
        <body name="robot_base" pos="0 0 0.5">{chain}
        </body>
        <geom name="seat" type="box" pos="1.0 0 0.45" size="0.25 0.25 0.05" class="furniture"/>
        <geom name="backrest" type="box" pos="1.22 0 0.8" size="0.03 0.25 0.35"
              class="furniture"/>
        <geom name="armrest" type="box" pos="0.85 0.28 0.78" size="0.2 0.05 0.03"
              class="furniture"/>
        <geom name="torso" type="capsule" fromto="1.02 0 0.55 1.0 0 1.02" size="0.14"
              class="person"/>
        <geom name="upper_arm" type="capsule" fromto="1.0 0.28 1.0 {_vec(elbow)}" size="0.04"
              class="person"/>
        <geom name="thigh_l" type="capsule" fromto="1.0 -0.1 0.55 0.65 -0.1 0.55" size="0.065"
              class="person"/>
        <geom name="thigh_r" type="capsule" fromto="1.0 0.1 0.55 0.65 0.1 0.55" size="0.065"
              class="person"/>
        <geom name="neck" type="capsule" fromto="1.0 0 1.05 {_vec(_HEAD)}" size="0.05"
              class="person"/>
{head}
{arm}
    </worldbody>
{_include_body(root / "actuator.xml")}
</mujoco>"""


class TraIRLAssistiveEnv(MujocoEnv, utils.EzPickle):
    r"""A Franka Panda arm assists a seated person: feeding, scratching an itch, drinking.

    ## Description
    The MuJoCo counterpart of Assistive Gym's tasks used by the TraIRL paper (Section 5.2):
    the arm stands on a pedestal in front of a seated person (head with a mouth site, torso,
    thighs, and the right arm lying on an armrest) and holds a tool: a spoon for
    ``feeding``, a scratcher for ``scratch_itch``, a cup for ``drinking``. With ``tremor``
    the target moves (the head for feeding and drinking, the forearm for scratching). A
    disabled joint does not respond to its action: it stays locked at its starting angle
    (its position target is held and its range is clamped around that angle); the action
    space is unchanged.

    | registered ID                             | task           | tremor | disabled joint |
    |-------------------------------------------|----------------|--------|----------------|
    | ``TraIRLFeeding-Static-v0``               | feeding        | no     | none           |
    | ``TraIRLFeeding-Tremor-v0``               | feeding        | yes    | none           |
    | ``TraIRLFeeding-StaticWristDisabled-v0``  | feeding        | no     | wrist (5)      |
    | ``TraIRLFeeding-TremorWristDisabled-v0``  | feeding        | yes    | wrist (5)      |
    | ``TraIRLScratchItch-Static-v0`` …         | scratch_itch   | as above               |
    | ``TraIRLDrinking-Static-v0``              | drinking       | no     | none           |
    | ``TraIRLDrinking-Tremor-v0``              | drinking       | yes    | none           |
    | ``TraIRLDrinking-StaticElbowDisabled-v0`` | drinking       | no     | elbow (3)      |
    | ``TraIRLDrinking-TremorElbowDisabled-v0`` | drinking       | yes    | elbow (3)      |

    Each ID also exists as ``-v1``: the same task with the robot placed anew in every
    episode (see Starting State); each feeding and scratch-itch ID also as ``-v2``, placed
    anew over twice the range.

    ## Action Space
    ``Box(-1, 1, (7,), float32)``: each arm joint's position target for the step is its
    current angle plus ``ACTION_SCALE = 0.05`` rad times the action (as in Assistive Gym;
    clipped to the actuators' ranges). The links are gravity-compensated, so a zero action
    holds the arm still.
    Index i is ``panda0_joint{i+1}``; the wrist is index 5 (``panda0_joint6``), the elbow
    index 3 (``panda0_joint4``). The gripper stays closed; the tool is fixed in the hand.

    ## Observation Space
    ``Box(-inf, inf, (25,), float64)``, one layout for every task:

    | index | observation                                                          |
    |-------|----------------------------------------------------------------------|
    | 0-6   | arm joint angles (rad), joints 1-7                                   |
    | 7-13  | arm joint velocities (rad/s)                                         |
    | 14-16 | tool-tip position (m), relative to the robot's base                  |
    | 17-20 | tool orientation, quaternion (w, x, y, z) in the world frame         |
    | 21-23 | target position minus tool-tip position (m): the mouth, or the itch  |
    | 24    | total normal contact force on the tool (N)                           |

    The tool tip is the spoon's bowl, the scratcher's tip, or the centre of the cup's rim.

    ## Rewards
    With ``d`` the tool-tip-to-target distance and ``a`` the action:

    * feeding: ``-d - 0.01 |a|^2 + 1.0 [d < 0.03]`` (the spoon inside the mouth region);
    * scratch itch: ``-d - 0.01 |a|^2 + 0.5 [d < 0.04 and 0.5 N <= F <= 10 N and v >= 0.05
      m/s] - 0.5 [F > 10 N]``, with ``F`` the contact force on the tool and ``v`` the tool
      tip's speed (scratching: moving along the skin at the itch with a comfortable force);
    * drinking: ``-d - 0.5 tilt - 0.01 |a|^2 + 1.0 [d < 0.04 and tilt < 0.3]``, with
      ``tilt`` the angle (rad) between the cup's axis and the vertical.

    ``info`` holds each term (``distance``, ``action_penalty``, ``bonus``, and ``force``,
    ``tool_speed``, ``force_penalty`` or ``tilt``) and ``goal_reached``: the bracketed
    success condition of the task (the paper's goal-state indicator for reward shaping).

    ## Starting State
    Each arm joint at ``HOME_QPOS + U(-0.1, 0.1)`` rad (the hand pointing at the person;
    for scratch itch ``TASK_HOME_QPOS["scratch_itch"]``, the hand over the forearm; for
    drinking ``TASK_HOME_QPOS["drinking"]``, the cup upright above and in front of the mouth,
    with the elbow at an angle from which the mouth is reachable when it is locked), at
    rest. The head (feeding, drinking) or the forearm (scratch itch) is offset by
    ``U(-0.03, 0.03)`` m per axis; tremor phases are drawn uniformly in ``[0, 2 pi)``. With
    ``placement_noise`` n (the ``-v1`` tasks: ``PLACEMENT_NOISE_V1``; ``-v2``:
    ``PLACEMENT_NOISE_V2``) the robot's base is
    moved by ``U(-n, n)`` per axis as well, so the goal lies in a new place in the robot's
    frame in every episode; the ``-v0`` tasks keep the base in one place.

    ## Episode End
    No termination; the registered tasks truncate after 200 steps (4 s).

    ## Arguments
    ``task`` (``"feeding"``, ``"scratch_itch"``, ``"drinking"``), ``tremor`` (bool),
    ``disabled_joints`` (arm joint indices 0-6), and MujocoEnv's ``render_mode``,
    ``width``, ``height``, ``default_camera_config``; ``placement_noise``, a float or
    (x, y, z) in m (0 for the ``-v0`` tasks, ``PLACEMENT_NOISE_V1[task]`` for ``-v1``,
    ``PLACEMENT_NOISE_V2[task]`` for ``-v2``). Tremor: ``TREMOR_AMPLITUDE`` (0.03 m head, 0.02 m forearm),
    ``TREMOR_FREQUENCY`` 1 Hz, ``TREMOR_NOISE`` 0.003 m with ``TREMOR_NOISE_TIME`` 0.2 s (an
    Ornstein-Uhlenbeck process; see the module constants).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "feeding",
        tremor: bool = False,
        disabled_joints: Sequence[int] = (),
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        default_camera_config: dict | None = None,
        placement_noise: float | Sequence[float] = 0.0,
    ):
        if task not in TASK_KINDS:
            raise ValueError(f"task must be one of {TASK_KINDS}, got {task!r}")
        joints = tuple(int(j) for j in disabled_joints)
        bad = [j for j in joints if not 0 <= j < len(ARM_JOINTS)]
        if bad or len(set(joints)) != len(joints):
            raise ValueError(
                f"disabled_joints must be distinct arm joint indices 0-6, got {disabled_joints!r}"
            )
        noise = _placement_noise(placement_noise)
        if noise is None:
            raise ValueError(
                "placement_noise must be a non-negative float or three of them (x, y, z in "
                f"m), got {placement_noise!r}"
            )
        utils.EzPickle.__init__(
            self,
            task,
            tremor,
            joints,
            render_mode,
            width,
            height,
            default_camera_config,
            tuple(noise),
        )
        self.placement_noise = noise
        self.task, self.tremor, self.disabled_joints = task, bool(tremor), joints
        self._disabled = list(joints)  # index list for the action hot path
        self._xml = scene_xml(task)
        observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float64)
        MujocoEnv.__init__(
            self,
            str(franka_assets_dir() / "chain.xml"),  # for Gymnasium's path check only
            FRAME_SKIP,
            observation_space=observation_space,
            render_mode=render_mode,
            width=width,
            height=height,
            default_camera_config=default_camera_config or DEFAULT_CAMERA,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (len(ARM_JOINTS),), np.float32)
        m = self.model
        self._qpos_idx = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._qvel_idx = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
        self._joint_ids = np.array([m.joint(j).id for j in ARM_JOINTS])
        self._default_range = m.jnt_range[self._joint_ids].copy()
        self._ctrl_range = m.actuator_ctrlrange[: len(ARM_JOINTS)].copy()
        self._tool_geoms = {m.geom("tool_handle").id, m.geom("tool_head").id}
        self._tip = m.site("tool_tip").id
        self._tool_body = m.body("tool").id
        self._base = m.body("robot_base").id
        self._base_home = m.body_pos[self._base].copy()
        self._pedestal = m.geom("pedestal").id
        self._pedestal_home = m.geom_pos[self._pedestal].copy()
        self._placement = np.zeros(3)
        target_body = "forearm" if task == "scratch_itch" else "head"
        self._target_site = m.site("itch" if task == "scratch_itch" else "mouth").id
        self._mocap_body = m.body(target_body).id
        self._mocap = m.body_mocapid[self._mocap_body]
        self._mocap_home = m.body_pos[self._mocap_body].copy()
        self._cup_axis = m.site("cup_axis").id if task == "drinking" else None
        self._target_ctrl = np.zeros(len(ARM_JOINTS))
        self._locked = np.zeros(len(ARM_JOINTS))
        self._time = 0.0
        self._phases = np.zeros(2)
        self._offset = np.zeros(3)
        self._noise = np.zeros(3)
        self._last_tip = np.zeros(3)

    def _initialize_simulation(self):
        model = mujoco.MjModel.from_xml_string(self._xml)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    # -- the scene's moving parts ------------------------------------------------------------
    def _target_position(self) -> np.ndarray:
        pos = self._mocap_home + self._offset
        if self.tremor:
            amp, w = TREMOR_AMPLITUDE[self.task], 2 * np.pi * TREMOR_FREQUENCY * self._time
            pos = pos + amp * np.array(
                [0.0, np.sin(w + self._phases[0]), np.sin(1.3 * w + self._phases[1])]
            )
            pos = pos + self._noise
        return pos

    def _advance_noise(self) -> None:
        c = np.exp(-self.dt / TREMOR_NOISE_TIME)
        eps = self.np_random.normal(0.0, 1.0, 3)
        self._noise = c * self._noise + np.sqrt(1.0 - c * c) * TREMOR_NOISE * eps

    def _move_target(self) -> None:
        self.data.mocap_pos[self._mocap] = self._target_position()

    def _contact_force(self) -> float:
        total, force = 0.0, np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if c.geom1 in self._tool_geoms or c.geom2 in self._tool_geoms:
                mujoco.mj_contactForce(self.model, self.data, i, force)
                total += abs(force[0])
        return total

    def _tilt(self) -> float:
        axis = self.data.site_xmat[self._cup_axis].reshape(3, 3)[:, 2]
        return float(np.arccos(np.clip(abs(axis[2]), -1.0, 1.0)))

    def _get_obs(self, force: float | None = None) -> np.ndarray:
        d = self.data
        tip = d.site_xpos[self._tip]
        quat = d.xquat[self._tool_body]
        target = d.site_xpos[self._target_site]
        force = self._contact_force() if force is None else force
        return np.concatenate(
            [
                d.qpos[self._qpos_idx],
                d.qvel[self._qvel_idx],
                tip - d.xpos[self._base],
                quat,
                target - tip,
                [force],
            ]
        )

    # -- gymnasium API -----------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        rng = self.np_random
        qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
        home = TASK_HOME_QPOS.get(self.task, HOME_QPOS)
        start = home + rng.uniform(-HOME_NOISE, HOME_NOISE, len(ARM_JOINTS))
        start = np.clip(start, self._default_range[:, 0], self._default_range[:, 1])
        qpos[self._qpos_idx] = start
        qvel[:] = 0.0
        self._offset = rng.uniform(-TARGET_NOISE, TARGET_NOISE, 3)
        self._phases = rng.uniform(0.0, 2 * np.pi, 2)
        self._noise = rng.normal(0.0, TREMOR_NOISE, 3) if self.tremor else np.zeros(3)
        self._time = 0.0
        if np.any(self.placement_noise > 0):  # drawn last: the v0 tasks' draws are unchanged
            self._placement = rng.uniform(-self.placement_noise, self.placement_noise)
            self.model.body_pos[self._base] = self._base_home + self._placement
            self.model.geom_pos[self._pedestal] = self._pedestal_home + self._placement
        self._target_ctrl = start.copy()
        self._locked = start.copy()
        ranges = self._default_range.copy()
        for j in self.disabled_joints:
            ranges[j] = start[j] - 1e-3, start[j] + 1e-3
        self.model.jnt_range[self._joint_ids] = ranges
        self.data.ctrl[: len(ARM_JOINTS)] = start
        self.data.ctrl[len(ARM_JOINTS) :] = 0.0  # the gripper stays closed
        self.set_state(qpos, qvel)
        self._move_target()
        mujoco.mj_forward(self.model, self.data)
        self._last_tip = self.data.site_xpos[self._tip].copy()
        return self._get_obs()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if a.shape != (len(ARM_JOINTS),):
            raise ValueError(f"expected an action of shape (7,), found shape {a.shape}")
        # As in Assistive Gym: the new position target is the joint's current angle plus the
        # scaled action (so targets never run ahead of a slow arm).
        target = self.data.qpos[self._qpos_idx] + ACTION_SCALE * a
        target[self._disabled] = self._locked[self._disabled]
        self._target_ctrl = np.clip(target, self._ctrl_range[:, 0], self._ctrl_range[:, 1])
        ctrl = self.data.ctrl.copy()
        ctrl[: len(ARM_JOINTS)] = self._target_ctrl
        self._time += self.dt
        if self.tremor:
            self._advance_noise()
        self._move_target()
        self._step_mujoco_simulation(ctrl, self.frame_skip)
        force = self._contact_force()
        obs = self._get_obs(force)
        reward, info = self._reward(a, force)
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, False, info

    def _reward(self, action: np.ndarray, force: float) -> tuple[float, dict]:
        tip = self.data.site_xpos[self._tip]
        distance = float(np.linalg.norm(self.data.site_xpos[self._target_site] - tip))
        speed = float(np.linalg.norm(tip - self._last_tip)) / self.dt
        self._last_tip = tip.copy()
        action_penalty = ACTION_WEIGHT * float(action @ action)
        info = {"distance": distance, "action_penalty": action_penalty, "force": force}
        if self.task == "feeding":
            goal = distance < MOUTH_RADIUS
            bonus = FEEDING_BONUS * goal
            reward = -distance - action_penalty + bonus
        elif self.task == "drinking":
            tilt = self._tilt()
            goal = distance < DRINK_RADIUS and tilt < DRINK_MAX_TILT
            bonus = DRINK_BONUS * goal
            reward = -distance - DRINK_TILT_WEIGHT * tilt - action_penalty + bonus
            info["tilt"] = tilt
        else:
            low, high = SCRATCH_FORCE_RANGE
            goal = distance < ITCH_RADIUS and low <= force <= high and speed >= SCRATCH_MIN_SPEED
            bonus = SCRATCH_REWARD * goal
            penalty = SCRATCH_FORCE_PENALTY * (force > high)
            reward = -distance - action_penalty + bonus - penalty
            info["tool_speed"] = speed
            info["force_penalty"] = penalty
        info["bonus"] = float(bonus)
        info["goal_reached"] = bool(goal)
        return float(reward), info


def scripted_reach_action(env: TraIRLAssistiveEnv, obs: np.ndarray) -> np.ndarray:
    """A scripted controller: move the tool tip straight to the target (and keep the cup
    upright when drinking), by damped least squares on the tip's Jacobian.

    It moves only the joints that respond (a disabled joint's Jacobian column is dropped).
    When drinking it aims 3 cm in front of the mouth (the person faces -x), still inside the
    0.04 m goal radius: aimed at the mouth itself the cup's side meets the face first and
    it stalls (goal in 44% of 25 seeded ``Drinking-StaticElbowDisabled`` episodes, 96%
    aimed in front; ``Drinking-Static``: 48% and 100%; ``scripts/assistive_diagnostics.py``).
    It is not an expert (it never scratches) and is not used for training; the tests use it
    to show each task's goal is reachable, and the contact sheet
    (``scripts/assistive_contact_sheet.py``) to pose the arm.
    """
    position_error = obs[21:24] + (DRINK_APPROACH if env.task == "drinking" else 0.0)
    dq = dls_joint_step(env, position_error, damping=0.05)
    return np.clip(0.5 * dq / ACTION_SCALE, -1.0, 1.0).astype(np.float32)


def dls_joint_step(env: TraIRLAssistiveEnv, position_error: np.ndarray, damping: float):
    """Joint-angle change (7,) that moves the tool tip by ``position_error`` (and, when
    drinking, turns the cup towards upright), by damped least squares on the tip's Jacobian
    at ``env.data``'s current positions; disabled joints get no share (their columns are
    dropped). Shared by ``scripted_reach_action`` and ``scripts/assistive_diagnostics.py``.
    """
    m, d = env.model, env.data
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, env._tip)
    jacp, jacr = jacp[:, env._qvel_idx], jacr[:, env._qvel_idx]
    jacp[:, env._disabled] = jacr[:, env._disabled] = 0.0
    rows, goal = [jacp], [position_error]
    if env.task == "drinking":
        axis = d.site_xmat[env._cup_axis].reshape(3, 3)[:, 2]
        rows.append(0.3 * jacr)
        goal.append(0.3 * np.cross(axis, [0.0, 0.0, 1.0]))
    a, b = np.vstack(rows), np.concatenate(goal)
    return a.T @ np.linalg.solve(a @ a.T + damping**2 * np.eye(len(b)), b)
