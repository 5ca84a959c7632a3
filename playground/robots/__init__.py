"""Robot descriptions in and out of the playground: URDF export and import.

>>> from playground.robots import arm_from_urdf, arm_to_urdf
>>> from playground.kinematics.arm import get_arm
>>> arm_from_urdf(arm_to_urdf(get_arm("planar2"))).task
'xy'
"""

from .urdf import arm_from_urdf, arm_to_urdf

__all__ = ["arm_from_urdf", "arm_to_urdf"]
