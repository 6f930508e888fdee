"""vunet-gym: simulated camera-only safety for mobile robots.

Importing the package registers the Gymnasium environments (``vunet_gym/Static-v0``,
``vunet_gym/Pedestrians-v0``, ``vunet_gym/Crossing-v0``) without importing pybullet or torch.
"""

from vunet_gym.envs.registration import register_envs

__version__ = "0.1.0"

register_envs()
