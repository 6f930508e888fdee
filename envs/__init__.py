"""The pybullet world: buildings, robot, pedestrians, cameras and the Gymnasium environments."""
