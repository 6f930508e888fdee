"""The robot's and the world's fixed numbers, in one place (plain Python: no pybullet, no torch).

Units: metres, seconds, radians. The nets, shields and evaluation read these too.
"""

CONTROL_HZ = 3
"""Control rate (Hz): the paper's 3 Hz sampling; one command is held for CONTROL_PERIOD."""
CONTROL_PERIOD = 1.0 / CONTROL_HZ
"""Seconds per control period (1/3 s)."""
PHYSICS_HZ = 240
"""Physics rate (Hz); a multiple of CONTROL_HZ."""
V_MAX = 0.5
"""Linear velocity limit, m/s (|v| <= V_MAX)."""
W_MAX = 1.0
"""Angular velocity limit, rad/s (|omega| <= W_MAX)."""
ROBOT_RADIUS = 0.176
"""Kobuki base radius, m."""
WHEEL_SEPARATION = 0.230
"""Distance between the driven wheels, m."""
WHEEL_RADIUS = 0.035
"""Driven wheel radius, m."""
BODY_BOTTOM, BODY_TOP = 0.015, 0.42
"""Height band of the robot's body above the floor, m: boxes reaching into it are obstacles."""
CAMERA_HEIGHT = 0.46
"""Height of the fisheye camera's centre above the floor, m."""
LENS_FOV_DEG = 190.0
"""Field of view of the THETA-S-like front lens, degrees (equidistant model)."""
IMAGE_SIZE = 128
"""Side of the GS-style model input, the front lens circle, pixels."""
