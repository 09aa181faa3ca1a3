"""Ant with disabled legs: the TraIRL paper's Ant source and target tasks."""

from __future__ import annotations

from collections.abc import Sequence

from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from gym_trairl.envs.disability import disable_limbs, disabled_joint_ids, quiet_model_loading

#: Number of legs; leg ``k`` is driven by action indices ``2k`` (hip) and ``2k + 1`` (ankle).
ANT_NUM_LEGS = 4


#: What each of the 27 observation dimensions is (Gymnasium's Ant-v5 table, without the
#: contact forces); leg k's hip and ankle are Gymnasium's ``hip_{k+1}`` and ``ankle_{k+1}``.
ANT_OBSERVATION_NAMES: tuple[str, ...] = (
    "torso z",
    "torso orientation w",
    "torso orientation x",
    "torso orientation y",
    "torso orientation z",
    *(f"leg {k} {part} angle" for k in range(4) for part in ("hip", "ankle")),
    "torso x velocity (forward)",
    "torso y velocity",
    "torso z velocity",
    "torso x angular velocity",
    "torso y angular velocity",
    "torso z angular velocity",
    *(f"leg {k} {part} angular velocity" for k in range(4) for part in ("hip", "ankle")),
)


class TraIRLAntEnv(AntEnv):
    r"""Gymnasium's ``Ant-v5`` in which any set of legs can be disabled.

    ## Description
    The quadruped of Gymnasium's ``Ant-v5`` runs forward (+x). In the TraIRL paper
    (Section 5.1, Table 2, appendix "Comprehensive Experiments") source and target tasks
    differ in which legs are disabled. A disabled leg keeps its joints but cannot respond to
    the action: its hip and ankle actuators have zero gear, so they apply no torque. It is
    drawn red in rendered frames.

    Leg ``k`` is the leg driven by action indices ``2k`` and ``2k + 1``. Seen from above
    with the ant facing +x (forward) and +y to its left:

    | leg | action indices | joints               | body in ``ant.xml``  | where       |
    |-----|----------------|----------------------|----------------------|-------------|
    | 0   | 0, 1           | ``hip_4``, ``ankle_4`` | ``right_back_leg``   | front-right (+x, -y) |
    | 1   | 2, 3           | ``hip_1``, ``ankle_1`` | ``front_left_leg``   | front-left (+x, +y)  |
    | 2   | 4, 5           | ``hip_2``, ``ankle_2`` | ``front_right_leg``  | rear-left (-x, +y)   |
    | 3   | 6, 7           | ``hip_3``, ``ankle_3`` | ``back_leg``         | rear-right (-x, -y)  |

    (The XML's body names predate Gymnasium's +x forward convention; the last column is
    where each leg attaches to the torso.) Registered IDs: ``TraIRLAnt-NoDisability-v0``,
    ``TraIRLAnt-Leg{k}Disabled-v0`` for one leg and ``TraIRLAnt-Legs{jk...}Disabled-v0``
    for two or three legs, e.g. ``TraIRLAnt-Legs12Disabled-v0`` has ``disabled_legs=(1, 2)``.

    ## Action Space
    ``Box(-1, 1, (8,), float32)``, exactly as in ``Ant-v5``, whatever is disabled.

    ## Observation Space
    ``Box(-inf, inf, (27,), float64)``: ``Ant-v5`` without the contact forces, as in the
    paper (``include_cfrc_ext_in_observation=False`` is this class's default). Indices 0-12
    are positions (torso z, torso orientation quaternion w, x, y, z, then hip_1, ankle_1,
    hip_2, ankle_2, hip_3, ankle_3, hip_4, ankle_4 angles), indices 13-26 velocities (torso
    linear x, y, z and angular x, y, z velocity, then the eight joint velocities in the same
    order). The torso's x, y position is excluded by default.

    ## Rewards
    ``Ant-v5``'s: ``healthy_reward + forward_reward_weight * x_velocity - ctrl_cost_weight *
    sum(action**2) - contact_cost``. The control cost is charged on the *whole* action, the
    disabled actuators' entries included. ``info`` holds ``reward_forward``, ``reward_ctrl``,
    ``reward_contact``, ``reward_survive``, ``x_position``, ``y_position``, ``x_velocity``,
    ``y_velocity`` and ``distance_from_origin``, and ``torso_flipped``: whether the torso's
    up axis points below the horizon (turned more than 90 degrees from upright).

    ## Starting State
    ``Ant-v5``'s: the initial pose plus uniform noise in
    ``[-reset_noise_scale, reset_noise_scale]`` on positions and standard normal noise times
    ``reset_noise_scale`` on velocities.

    ## Episode End
    Terminates when the torso's z leaves ``healthy_z_range`` (``(0.2, 1.0)``) or the state
    is not finite (``terminate_when_unhealthy=True``). The registered IDs truncate after
    1000 steps.

    ## Version History
    * v0: ``info["torso_flipped"]`` reports a torso turned past 90 degrees.

    ## Arguments
    | argument        | default | description |
    |-----------------|---------|-------------|
    | ``disabled_legs`` | ``()`` | indices (0-3) of the legs that cannot respond to the action |
    | ``include_cfrc_ext_in_observation`` | ``False`` | ``Ant-v5``'s default is ``True`` (105-dim observation); the paper uses 27 dims |
    | every other keyword | | passed to ``AntEnv`` (``xml_file``, ``frame_skip=5``, ``forward_reward_weight=1``, ``ctrl_cost_weight=0.5``, ``contact_cost_weight=5e-4``, ``healthy_reward=1.0``, ``terminate_when_unhealthy=True``, ``healthy_z_range=(0.2, 1.0)``, ``reset_noise_scale=0.1``, ``render_mode``, ...) |
    """

    def __init__(
        self,
        disabled_legs: Sequence[int] = (),
        include_cfrc_ext_in_observation: bool = False,
        **kwargs,
    ):
        try:
            legs = tuple(sorted({int(leg) for leg in disabled_legs}))
        except (TypeError, ValueError):
            raise ValueError(
                f"disabled_legs must be a sequence of leg indices in 0..{ANT_NUM_LEGS - 1}, "
                f"got {disabled_legs!r}"
            ) from None
        if any(leg < 0 or leg >= ANT_NUM_LEGS for leg in legs):
            raise ValueError(
                f"disabled_legs must be leg indices in 0..{ANT_NUM_LEGS - 1}, got {disabled_legs!r}"
            )
        with quiet_model_loading():
            super().__init__(
                include_cfrc_ext_in_observation=include_cfrc_ext_in_observation, **kwargs
            )
        utils.EzPickle.__init__(
            self,
            disabled_legs=legs,
            include_cfrc_ext_in_observation=include_cfrc_ext_in_observation,
            **kwargs,
        )
        #: The disabled legs, sorted.
        self.disabled_legs: tuple[int, ...] = legs
        actuators = [a for leg in legs for a in (2 * leg, 2 * leg + 1)]
        #: Indices into the action of the actuators that apply no torque.
        self.disabled_actuators: tuple[int, ...] = tuple(actuators)
        #: MuJoCo joint ids of the disabled joints.
        self.disabled_joints: tuple[int, ...] = tuple(disabled_joint_ids(self.model, actuators))
        # A leg's subtree starts at the parent of its hip joint's body (the body on the torso).
        hips = self.disabled_joints[0::2]
        roots = [int(self.model.body_parentid[self.model.jnt_bodyid[j]]) for j in hips]
        #: MuJoCo geom ids drawn red.
        self.disabled_geoms: tuple[int, ...] = tuple(disable_limbs(self.model, actuators, roots))

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        _, x, y, _ = self.data.qpos[3:7]  # the torso's quaternion (w, x, y, z)
        info["torso_flipped"] = bool(1.0 - 2.0 * (x * x + y * y) < 0.0)  # up axis's z
        return obs, reward, terminated, truncated, info
