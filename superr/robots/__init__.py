"""Robots for superr: example-robot-data loaders and inertial-parameter descriptions.

>>> robot = superr.robots.load("panda", dt=0.02, payload=Payload("panda_hand", 0.5))
>>> robot.model, robot.x0, robot.u0          # the action model, rest posture, holding torques

:func:`load` (module :mod:`superr.robots.loader`) builds a
:class:`~superr.actions.multibody.MultibodyModel`; :class:`Payload` and :class:`BodyParameters`
(:mod:`superr.actions.multibody_params`) make inertial parameters the model's uncertain ``p``,
:class:`ThrustCoefficients` the rotors' thrust scales; :class:`FramePositionCost`
(:mod:`superr.robots.costs`) adds a frame-position term to a quadratic cost (a reach task).
"""

from ..actions.multibody_actuation import ThrustCoefficients
from ..actions.multibody_params import BodyParameters, Payload
from .costs import FramePositionCost
from .loader import ROBOTS, Robot, load

__all__ = ["ROBOTS", "BodyParameters", "FramePositionCost", "Payload", "Robot",
           "ThrustCoefficients", "load"]
