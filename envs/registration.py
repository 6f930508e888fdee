"""Gymnasium registration of the vunet_gym environments (no pybullet import here)."""

import gymnasium

ENV_IDS = ("vunet_gym/Static-v0", "vunet_gym/Pedestrians-v0", "vunet_gym/Crossing-v0")
SCENARIOS = {"Static": "vunet_gym/Static-v0", "Pedestrians": "vunet_gym/Pedestrians-v0",
             "Crossing": "vunet_gym/Crossing-v0"}
"""Scenario names used on the command line and in tables -> env ids."""
_ENTRY_POINTS = {
    "vunet_gym/Static-v0": "vunet_gym.envs.world_env:StaticEnv",
    "vunet_gym/Pedestrians-v0": "vunet_gym.envs.world_env:PedestriansEnv",
    "vunet_gym/Crossing-v0": "vunet_gym.envs.world_env:CrossingEnv",
}


def register_envs() -> None:
    """Register every vunet_gym environment id once (idempotent)."""
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, max_episode_steps=300)
