"""``vunet-gym bench physics``: the kinematic default physics against the 240 Hz dynamic
reference, on command sequences recorded from the scripted drivers over many buildings.

Two comparisons, both on the same recorded episodes (the dynamic world driven closed-loop by
the careful, reckless and noisy drivers):

- **per period**: from the dynamic robot's state at the start of every period (pose, wheel
  speeds, command), the kinematic robot drives one period; its collision with the building, its
  fall and its pose are compared with the dynamic robot's;
- **per episode**: the same driver and seed drive a kinematic world closed-loop; the episode's
  end (collision, fall, or neither) is compared. (Replaying the recorded commands open-loop
  would not do: a closed-loop driver's commands correct its own heading, and without the
  correction 2 degrees of heading difference in one period grow into different paths.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from vunet_gym.envs.building import DROP
from vunet_gym.envs.constants import ROBOT_RADIUS
from vunet_gym.envs.drivers import make_driver
from vunet_gym.envs.kinematics import BoxContacts, KinematicTurtlebot
from vunet_gym.envs.world_env import CrossingEnv, PedestriansEnv, StaticEnv

STYLES = ("careful", "reckless", "noisy")
WORLDS = (StaticEnv, PedestriansEnv, CrossingEnv)


@dataclass
class Agreement:
    """Counts and errors of :func:`physics_agreement` (collisions are with the building)."""

    periods: int = 0
    collisions_both: int = 0
    collisions_dynamic_only: int = 0
    collisions_kinematic_only: int = 0
    falls_both: int = 0
    falls_differ: int = 0
    episodes: int = 0
    episodes_same_event: int = 0
    events_dynamic: int = 0
    pose_errors_m: list[float] | None = None
    yaw_errors_rad: list[float] | None = None
    missed_gaps_m: list[float] | None = None  # dynamic-only collisions: the kinematic disc's gap

    def summary(self) -> dict[str, float]:
        """The figures a person reads: agreement rates, pose errors (metres, degrees)."""
        pos = np.asarray(self.pose_errors_m or [np.nan])  # nan: no collision-free period
        yaw = np.asarray(self.yaw_errors_rad or [np.nan])
        hits = self.collisions_both + self.collisions_dynamic_only + self.collisions_kinematic_only
        differ = self.collisions_dynamic_only + self.collisions_kinematic_only + self.falls_differ
        return {
            "periods": self.periods, "episodes": self.episodes,
            "period_agreement": 1.0 - differ / max(self.periods, 1),
            "collision_periods": hits, "collisions_both": self.collisions_both,
            "collisions_dynamic_only": self.collisions_dynamic_only,
            "collisions_kinematic_only": self.collisions_kinematic_only,
            "collision_agreement": self.collisions_both / max(hits, 1),
            "falls_both": self.falls_both, "falls_differ": self.falls_differ,
            "episode_agreement": self.episodes_same_event / max(self.episodes, 1),
            "episodes_with_event": self.events_dynamic,
            "pose_error_mean_m": float(pos.mean()),
            "pose_error_p99_m": float(np.quantile(pos, .99)),
            "pose_error_max_m": float(pos.max()),
            "yaw_error_p99_deg": float(np.degrees(np.quantile(yaw, .99))),
            "missed_gap_max_m": max(self.missed_gaps_m, default=0.0),
        }


def _end(info: dict) -> str:
    """How an episode ended: "collision", "fall" or "none"."""
    return "collision" if info["collision"] else "fall" if info["fall"] else "none"


def _record(world: type, building: int, style: str, steps: int, seed: int,
            agree: Agreement) -> str:
    """Drive one dynamic episode, compare every period with a kinematic one from the same
    state; returns how the episode ended (:func:`_end`)."""
    env = world(physics="dynamic", image_view=None, buildings=[building])
    try:
        env.reset(seed=seed)
        driver = make_driver(style, seed)
        robot = env.robot
        twin = KinematicTurtlebot(BoxContacts(env.plan.boxes), env.dt, robot.substeps)
        hits: list[bool] = []
        advance = robot.advance
        robot.advance = lambda: hits.append(advance()) or hits[-1]
        for _ in range(steps):
            action = np.asarray(driver(env), np.float64)
            twin.set_state((env.pose, robot.rim_speeds(), np.zeros(2)))
            twin.set_twist(*env._check_action(action))
            path = twin.path()[0]
            kin_hit = twin.advance()
            _, _, terminated, truncated, info = env.step(action)
            _compare(agree, env, hits[-1], kin_hit, twin.pose())
            if hits[-1] and not kin_hit:  # how near the kinematic disc came
                gaps = twin.contacts.gaps(path[:, :2], ROBOT_RADIUS)
                agree.missed_gaps_m.append(float(gaps.min(initial=1.0)))
            if terminated or truncated:
                break
        return _end(info)
    finally:
        env.close()


def _compare(agree: Agreement, env, dyn_hit: bool, kin_hit: bool, kin_pose: np.ndarray) -> None:
    agree.periods += 1
    agree.collisions_both += dyn_hit and kin_hit
    agree.collisions_dynamic_only += dyn_hit and not kin_hit
    agree.collisions_kinematic_only += kin_hit and not dyn_hit
    falls = env.plan.cell_values(np.stack([env.pose[:2], kin_pose[:2]])) == DROP
    agree.falls_both += bool(falls.all())
    agree.falls_differ += bool(falls[0] != falls[1])
    if not (dyn_hit or kin_hit):  # after a contact the dynamic robot is pushed around
        d = kin_pose - env.pose
        agree.pose_errors_m.append(float(np.hypot(d[0], d[1])))
        agree.yaw_errors_rad.append(abs(float(np.arctan2(np.sin(d[2]), np.cos(d[2])))))


def _drive(world: type, building: int, style: str, steps: int, seed: int) -> str:
    """How a kinematic episode driven by ``style`` ends (:func:`_end`)."""
    env = world(image_view=None, buildings=[building])
    try:
        env.reset(seed=seed)
        driver = make_driver(style, seed)
        for _ in range(steps):
            _, _, terminated, truncated, info = env.step(driver(env))
            if terminated or truncated:
                break
        return _end(info)
    finally:
        env.close()


def physics_agreement(buildings: int = 30, steps: int = 100, first_building: int = 1000,
                      progress: bool = True) -> dict[str, float]:
    """Compare the physics on ``buildings`` buildings (seeds ``first_building`` ...), each
    driven by every style of ``STYLES`` for up to ``steps`` periods, the scenario cycling over
    Static / Pedestrians / Crossing. Returns :meth:`Agreement.summary`."""
    if buildings < 1 or steps < 1:
        raise ValueError(f"need buildings >= 1 and steps >= 1, got buildings={buildings}, "
                         f"steps={steps}")
    agree = Agreement(pose_errors_m=[], yaw_errors_rad=[], missed_gaps_m=[])
    jobs = [(WORLDS[i % len(WORLDS)], first_building + i, style)
            for i in range(buildings) for style in STYLES]
    for world, building, style in tqdm(jobs, desc="physics", disable=not progress):
        seed = building
        dynamic = _record(world, building, style, steps, seed, agree)
        agree.episodes += 1
        agree.events_dynamic += dynamic != "none"
        agree.episodes_same_event += _drive(world, building, style, steps, seed) == dynamic
    return agree.summary()


def format_agreement(r: dict[str, float]) -> str:
    """The result of :func:`physics_agreement` for a person."""
    return (f"kinematic vs dynamic physics on {r['episodes']} episodes, {r['periods']} periods:\n"
            f"  periods with the same collision and fall  {r['period_agreement']:.2%} "
            f"(target >= 99 %)\n"
            f"  collision periods  {r['collision_periods']}: both {r['collisions_both']}, "
            f"dynamic only {r['collisions_dynamic_only']}, kinematic only "
            f"{r['collisions_kinematic_only']} (the dynamic-only contacts: kinematic gaps up to "
            f"{1000 * r['missed_gap_max_m']:.1f} mm)\n"
            f"  fall periods  both {r['falls_both']}, differ {r['falls_differ']}\n"
            f"  pose after a period  mean {1000 * r['pose_error_mean_m']:.1f} mm, "
            f"p99 {1000 * r['pose_error_p99_m']:.1f} mm, max {1000 * r['pose_error_max_m']:.1f} "
            f"mm; heading p99 {r['yaw_error_p99_deg']:.2f} deg\n"
            f"  closed-loop episodes ending alike (collision / fall / neither)  "
            f"{r['episode_agreement']:.1%} ({r['episodes_with_event']} dynamic episodes ended "
            f"in a collision or fall)")
