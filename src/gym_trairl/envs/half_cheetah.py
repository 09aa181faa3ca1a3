"""HalfCheetah with disabled legs: the TraIRL paper's HalfCheetah source and target tasks."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv

from gym_trairl.envs.disability import disable_limbs, disabled_joint_ids, quiet_model_loading

#: The actuators (and joints, which share their names) of each HalfCheetah leg.
HALF_CHEETAH_LEGS: dict[str, tuple[str, ...]] = {
    "rear": ("bthigh", "bshin", "bfoot"),
    "front": ("fthigh", "fshin", "ffoot"),
}


#: What each of the 17 observation dimensions is (Gymnasium's HalfCheetah-v5 table).
HALF_CHEETAH_OBSERVATION_NAMES: tuple[str, ...] = (
    "rootz (front tip height)",
    "rooty (torso angle)",
    "bthigh angle",
    "bshin angle",
    "bfoot angle",
    "fthigh angle",
    "fshin angle",
    "ffoot angle",
    "rootx velocity (forward)",
    "rootz velocity",
    "rooty angular velocity",
    "bthigh angular velocity",
    "bshin angular velocity",
    "bfoot angular velocity",
    "fthigh angular velocity",
    "fshin angular velocity",
    "ffoot angular velocity",
)


class TraIRLHalfCheetahEnv(HalfCheetahEnv):
    r"""Gymnasium's ``HalfCheetah-v5`` in which whole legs can be disabled.

    ## Description
    The planar cheetah of Gymnasium's ``HalfCheetah-v5`` (Wawrzyński, 2009) runs forward.
    In the TraIRL paper (Section 5.1, Table 1a) the source tasks disable the rear or the front
    leg and the target task disables none. A disabled leg keeps its joints but cannot
    respond to the action: its three actuators have zero gear, so they apply no torque. It
    is drawn red in rendered frames.

    | registered ID                         | ``disabled_legs`` |
    |---------------------------------------|-------------------|
    | ``TraIRLHalfCheetah-NoDisability-v0``  | ``()``            |
    | ``TraIRLHalfCheetah-RearDisabled-v0``  | ``("rear",)``     |
    | ``TraIRLHalfCheetah-FrontDisabled-v0`` | ``("front",)``    |

    Two validation targets (not in the paper) disable no leg and scale every actuator's
    gear: ``TraIRLHalfCheetah-Weakened-v0`` by ``gear_scale=0.75`` and
    ``TraIRLHalfCheetah-Strengthened-v0`` by ``1.25``. Values of a training recipe are
    chosen on them, never on a test target. Like the test target ``NoDisability`` they have
    all six actuators; the stronger one can flip itself onto its back at least as easily.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``, exactly as in ``HalfCheetah-v5``, whatever is disabled.

    | index | actuator (joint) | leg   |
    |-------|------------------|-------|
    | 0     | ``bthigh``       | rear  |
    | 1     | ``bshin``        | rear  |
    | 2     | ``bfoot``        | rear  |
    | 3     | ``fthigh``       | front |
    | 4     | ``fshin``        | front |
    | 5     | ``ffoot``        | front |

    ## Observation Space
    ``Box(-inf, inf, (17,), float64)``, as in ``HalfCheetah-v5``: indices 0-7 are positions
    (root z, root angle, bthigh, bshin, bfoot, fthigh, fshin, ffoot angles), indices 8-16
    velocities (root x, z and angular velocity, then the six joint velocities in the same
    order). The root x position is excluded by default.

    ## Rewards
    ``HalfCheetah-v5``'s: ``forward_reward_weight * x_velocity - ctrl_cost_weight *
    sum(action**2)``. The control cost is charged on the *whole* action, the disabled
    actuators' entries included (the paper: the action is applied to all joints).
    ``info`` holds ``x_position``, ``x_velocity``, ``reward_forward`` and ``reward_ctrl``,
    and ``torso_flipped``: whether the torso is turned more than 90 degrees from upright
    (``|root angle| > pi / 2``, on its back or pitched onto its head), a state no expert
    visits and a learned reward may still pay for.

    ## Starting State
    ``HalfCheetah-v5``'s: the initial pose plus uniform noise in
    ``[-reset_noise_scale, reset_noise_scale]`` on positions and standard normal noise
    times ``reset_noise_scale`` on velocities.

    ## Episode End
    Never terminates. The registered IDs truncate after 1000 steps.

    ## Version History
    * v0: ``info["torso_flipped"]`` reports a torso turned past 90 degrees.

    ## Arguments
    | argument        | default | description |
    |-----------------|---------|-------------|
    | ``disabled_legs`` | ``()`` | which legs cannot respond to the action: any of ``"rear"``, ``"front"`` |
    | ``gear_scale`` | ``1.0`` | multiplies the gear of every actuator (a weaker or stronger cheetah); positive |
    | every other keyword | | passed to ``HalfCheetahEnv`` (``xml_file``, ``frame_skip=5``, ``forward_reward_weight=1.0``, ``ctrl_cost_weight=0.1``, ``reset_noise_scale=0.1``, ``exclude_current_positions_from_observation=True``, ``render_mode``, ``width``, ``height``, ...) |
    """

    def __init__(self, disabled_legs: Sequence[str] = (), gear_scale: float = 1.0, **kwargs):
        if not gear_scale > 0:
            raise ValueError(f"gear_scale must be positive, got {gear_scale!r}")
        legs = tuple(disabled_legs) if not isinstance(disabled_legs, str) else (disabled_legs,)
        unknown = [leg for leg in legs if leg not in HALF_CHEETAH_LEGS]
        if unknown:
            raise ValueError(
                f"disabled_legs must be a subset of {tuple(HALF_CHEETAH_LEGS)}, got {legs!r}"
            )
        with quiet_model_loading():
            super().__init__(**kwargs)
        utils.EzPickle.__init__(self, disabled_legs=legs, gear_scale=gear_scale, **kwargs)
        #: The factor on every actuator's gear.
        self.gear_scale = float(gear_scale)
        self.model.actuator_gear[:, 0] *= self.gear_scale
        #: The disabled legs, in the order given.
        self.disabled_legs: tuple[str, ...] = legs
        actuators = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            for leg in legs
            for name in HALF_CHEETAH_LEGS[leg]
        ]
        # The first joint of a leg (the thigh) is the root body of that leg's subtree.
        roots = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, HALF_CHEETAH_LEGS[leg][0])
            for leg in legs
        ]
        #: Indices into the action of the actuators that apply no torque.
        self.disabled_actuators: tuple[int, ...] = tuple(sorted(actuators))
        #: MuJoCo joint ids of the disabled joints.
        self.disabled_joints: tuple[int, ...] = tuple(
            disabled_joint_ids(self.model, self.disabled_actuators)
        )
        #: MuJoCo geom ids drawn red.
        self.disabled_geoms: tuple[int, ...] = tuple(disable_limbs(self.model, actuators, roots))

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["torso_flipped"] = bool(abs(self.data.qpos[2]) > 0.5 * np.pi)
        return obs, reward, terminated, truncated, info
