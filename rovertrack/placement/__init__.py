"""Base placement for the instrument arm: the arm's kinematics, the target surface, the move.

- :mod:`~rovertrack.placement.arm`: a URDF arm (Pinocchio): forward kinematics, Jacobians,
  manipulability, damped least-squares IK on tool point + approach axis.
- :mod:`~rovertrack.placement.surface`: the target's position and surface normal, with
  covariances, from a body stereo point cloud (a range-weighted plane fit).
- :mod:`~rovertrack.placement.base`: the rover move (dx, dy, dheading) within the rover's limits
  and a traversability hook that maximises the arm's manipulability at the target.
- :mod:`~rovertrack.placement.run`: ``rovertrack place``: per base-placement stop of a traverse.
"""

from __future__ import annotations

from rovertrack.placement.arm import DEFAULT_ARM_URDF, Arm, IKResult, default_arm, load_arm

__all__ = ["DEFAULT_ARM_URDF", "Arm", "IKResult", "default_arm", "load_arm"]
