"""auv_nacfb: 3D path following of an underactuated AUV with NACFB, over ROS 2."""

__version__ = '0.1.0'
