"""Disabling limbs of a MuJoCo model: zero torque, unchanged action space, drawn red.

Paper, Section 5.1: "the input actions are directly applied to all joints regardless of
whether a leg is disabled, the dynamics differ because the disabled legs cannot respond to
the input actions". We zero the gear of the disabled actuators in the loaded model, so
their joints receive no torque while the action space, the control cost (computed from the
action) and everything else stay those of the base Gymnasium environment.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import mujoco
import numpy as np

#: RGBA colour of the geoms of a disabled limb (Figure "Source and target tasks").
DISABLED_RGBA = np.array([0.9, 0.1, 0.1, 1.0])


def subtree_bodies(model: mujoco.MjModel, root_body: int) -> list[int]:
    """Return ``root_body`` and every body below it in the kinematic tree."""
    bodies = [root_body]
    for body in range(root_body + 1, model.nbody):
        # Bodies are stored in depth-first order, so a parent always precedes its children.
        if model.body_parentid[body] in bodies:
            bodies.append(body)
    return bodies


def disable_limbs(
    model: mujoco.MjModel, actuators: Iterable[int], limb_roots: Iterable[int]
) -> list[int]:
    """Cut the torque of ``actuators`` and paint the bodies below ``limb_roots`` red.

    Args:
        model: the loaded model, modified in place.
        actuators: indices of the actuators to disable (their gear is set to zero).
        limb_roots: body indices whose whole subtree is drawn in :data:`DISABLED_RGBA`.

    Returns:
        The indices of the geoms painted red.
    """
    for actuator in actuators:
        model.actuator_gear[actuator, :] = 0.0
    red_geoms: list[int] = []
    for root in limb_roots:
        for body in subtree_bodies(model, root):
            start, count = model.body_geomadr[body], model.body_geomnum[body]
            red_geoms.extend(range(start, start + count))
    for geom in red_geoms:
        # A material would override the geom colour when rendering.
        model.geom_matid[geom] = -1
        model.geom_rgba[geom] = DISABLED_RGBA
    return red_geoms


def disabled_joint_ids(model: mujoco.MjModel, actuators: Iterable[int]) -> list[int]:
    """Return the joints driven by ``actuators``."""
    return [int(model.actuator_trnid[a, 0]) for a in actuators]


@contextmanager
def quiet_model_loading() -> Iterator[None]:
    """While loading a Gymnasium model: drop MuJoCo's ``settotalmass`` deprecation warning.

    Gymnasium's ``half_cheetah.xml`` uses ``settotalmass``, which MuJoCo 4 deprecates; its
    default warning handler writes ``MUJOCO_LOG.TXT`` into the working directory on every
    ``gym.make``. Other MuJoCo warnings become Python ``RuntimeWarning`` s. The previous
    handler is restored afterwards, so nothing changes outside this block.
    """
    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if "settotalmass" not in message:
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)
