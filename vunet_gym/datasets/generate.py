"""Synthetic GO-Stanford-style data sets: generation, resumable and deterministic.

Kinds (each a sequence of frames at the 1/3 s control period):
- ``gs2``: the robot moves through static buildings, driven by the joypad-like scripted driver
  (cruise, turn, stop, reverse a little, approach things; some episodes end in a collision or a
  fall, so untraversable frames exist);
- ``gs3``: the robot stands still at a point while people walk past (one point per episode);
- ``gs3-moving``: the robot moves among walking people (test data, as in the paper);
- ``ped``: people keep crossing the robot's path (the paper's "Ped. DS");
- ``close``: close calls, the closed loop's own states: the evaluation's reckless driver
  (:class:`~vunet_gym.envs.drivers.PersistentReckless`) held by the shipped floor shield in
  multi-path in static buildings, so the robot slows, creeps up to walls and furniture and turns
  away at close range, where the shield's maps fail. Its frames depend on the floor shield's
  weights (recorded, as for ``onpolicy``) and runtime at generation time; the labels, as
  everywhere, are the simulator's;
- ``onpolicy``: the floor shield's own mistakes, for aggregating them into
  FloorNet-future's training (DAgger-style): episode i drives scenario ``i % 3`` (Static,
  Pedestrians, Crossing) with driver ``ONPOLICY_DRIVERS[i // 3 % 4]`` (the evaluation's
  careful, noisy and reckless teleoperators and the data sets' joypad one) through the floor
  shield in mode ``ONPOLICY_MODES[i // 12 % 2]``, with ``--shield-weights`` (default: the
  shipped FloorNet-future). Each frame is judged against the oracle (the simulator's look-ahead,
  :func:`~vunet_gym.shields.oracle_shield.judge_proposal`): ``false_stop`` where the shield
  changed a proposal the oracle finds safe (the evaluation's false stop), ``miss`` where the
  action it let through, held over its stop window (``stop_steps`` + 1 periods), collides or
  falls; ``vunet-gym train floornet-future --aggregate DIR`` trains on those
  frames (:class:`~vunet_gym.datasets.readers.FutureFloor` ``wrong``);
- ``doorway``: doorways between rooms, every room with its own floor material: the evaluation's
  careful driver starts 0.3-1.5 m before a door, facing through it, its goal 1-2 m into the
  next room, and the episode ends at the goal (static buildings). FloorNet-future reads a floor
  of another material past a threshold as not floor 5-20x as often as floor elsewhere, and the
  floor shield holds careful drivers there; in the other kinds such frames are about 3 % of the
  free ones.

No shipped model trains on ``close`` or ``doorway``: they are the data of the FloorNet training
options for those failure cases (``vunet-gym train floornet-future --extra-kinds doorway``,
:mod:`vunet_gym.training.recipes`), and ``doorway`` is in the default data sets so that those
options run on them as they are.

Storage: one HDF5 file per episode, ``DIR/<kind>/<kind>_<index>.h5`` (``<kind>_s<seed>_<index>.h5``
for a seed other than 0), with datasets ``images`` (T,128,128,3) uint8, ``twist`` (T,2) commanded
[v, omega] executed from frame t to t+1, ``odom_twist`` (T,2) measured over the same interval,
``pose`` (T,3) [x, y, yaw], ``traversable`` (T,) bool, ``floor`` (T,128,128) bool the front
lens's drivable-floor label (:func:`vunet_gym.envs.traversability.floor_label`),
``free_distance`` (T,) float32 metres the robot could drive straight ahead (capped at 5 m),
``people`` (T,n,2) float32 the people's positions (world, metres; n = 0 without people),
``collision`` / ``fall`` (T,) bool (True on the frame at which the robot is in collision / over
a drop-off; the episode ends there, and that last frame's twists are 0), optionally ``depth``
(T,60,80) float16 metres; attributes ``building``, ``split``, ``kind``, ``dt``, ``seed``,
``index``, and the run's ``steps``, ``buildings``, ``physics`` and ``looks`` (``--looks
varied``: the same buildings with every surface and the lighting drawn anew,
:data:`~vunet_gym.envs.building.LOOKS`); the shielded kinds (``close``, ``onpolicy``) also hold
``false_stop`` / ``miss`` (T,) bool (the decision at frame t against the oracle, as above) and
the attributes ``shield`` (the digest of the floor shield's weights), ``scenario``, ``driver``
and ``mode``. Files are written to a temporary name and
renamed, so a killed run leaves only whole files; a rerun skips finished episodes.
``DIR/manifest.json`` lists them all.

Splits are by building: the building pool of a run (``--buildings`` seeds derived from
``--seed``) is permuted and cut 70 / 15 / 15 into train / val / test, so every kind generated
with the same seed shares the same held-out buildings.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import asdict, dataclass, replace

import h5py
import numpy as np
from tqdm import tqdm

from vunet_gym.backends import make_backend, require_dir
from vunet_gym.datasets.splits import KINDS, SPLITS, building_splits
from vunet_gym.envs.constants import ROBOT_RADIUS
from vunet_gym.files import atomic_path, is_temp, locked_folder, remove_stale_temps, write_json

_ENV = {"gs2": "Static", "gs3": "Pedestrians", "gs3-moving": "Pedestrians", "ped": "Crossing",
        "close": "Static", "doorway": "Static"}
_DRIVER = {"gs2": "joypad", "gs3": None, "gs3-moving": "joypad", "ped": "noisy",
           "close": "reckless", "doorway": "careful"}
_SHIELDED = ("close", "onpolicy")  # kinds driven through the floor shield
ONPOLICY_SCENARIOS = ("Static", "Pedestrians", "Crossing")
ONPOLICY_DRIVERS = ("careful", "noisy", "reckless", "joypad")
ONPOLICY_MODES = ("multipath", "early_warning")


def episode_setting(kind: str, index: int) -> tuple[str, str | None, str]:
    """(scenario, driver style or None, shield mode) of episode ``index`` of ``kind``."""
    if kind == "onpolicy":
        return (ONPOLICY_SCENARIOS[index % 3], ONPOLICY_DRIVERS[index // 3 % 4],
                ONPOLICY_MODES[index // 12 % 2])
    return _ENV[kind], _DRIVER[kind], "multipath"


@dataclass(frozen=True)
class GenConfig:
    """One generation run; the same config always produces byte-identical images."""

    kind: str
    out: str
    episodes: int
    steps: int = 100
    seed: int = 0
    buildings: int = 40
    depth: bool = False
    physics: str = "kinematic"  # the world's physics (WorldEnv config "physics")
    looks: str = "default"  # the buildings' surfaces (WorldEnv config "looks")
    shield_weights: str | None = None  # shielded kinds: the floor shield's file; None = shipped

    def run_settings(self) -> dict[str, int | str]:
        """What an episode file records of its run and a resumed run must match: ``steps``,
        ``buildings`` (the pool, which picks episode i's building), ``physics`` and ``looks``,
        and for the shielded kinds ``shield`` (the digest of the floor shield's weights). Kind,
        seed and index are in the file's path."""
        settings: dict[str, int | str] = {"steps": self.steps, "buildings": self.buildings,
                                          "physics": self.physics, "looks": self.looks}
        if self.kind in _SHIELDED:
            settings["shield"] = _shield_digest(self.shield_weights)
        return settings

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        for name in ("episodes", "steps", "buildings"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.shield_weights is not None:
            if self.kind not in _SHIELDED:
                raise ValueError(f"shield_weights applies to the shielded kinds {_SHIELDED}, "
                                 f"not to {self.kind!r}")
            if not os.path.isfile(self.shield_weights):
                raise FileNotFoundError(f"shield_weights: no weights file {self.shield_weights}")


def _shield_digest(weights: str | None) -> str:
    """The digest of the floor shield's FloorNet-future: ``weights``, else the shipped one."""
    from pathlib import Path

    from vunet_gym.provenance import shipped_weights_digest, weights_digest
    from vunet_gym.shields.floor_shield import FLOOR_WEIGHTS

    if weights is not None:
        return weights_digest(Path(weights))
    return shipped_weights_digest(tuple(sorted(set(FLOOR_WEIGHTS.values()))))


def _episode_seed(cfg: GenConfig, index: int) -> int:
    text = f"{cfg.seed}-{cfg.kind}-{index}".encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little")


def episode_path(cfg: GenConfig, index: int) -> str:
    """``DIR/<kind>/<kind>_<index>.h5``; runs of another seed add ``_s<seed>`` before the index,
    so one directory can hold the episodes of several building pools."""
    run = "" if cfg.seed == 0 else f"_s{cfg.seed}"
    return os.path.join(cfg.out, cfg.kind, f"{cfg.kind}{run}_{index:05d}.h5")


def _make_env(cfg: GenConfig, scenario: str, mode: str):
    from vunet_gym.envs.world_env import CrossingEnv, PedestriansEnv, StaticEnv

    cls = {"Static": StaticEnv, "Pedestrians": PedestriansEnv, "Crossing": CrossingEnv}
    env = cls[scenario](depth=cfg.depth, floor_labels=True, physics=cfg.physics,
                        looks=cfg.looks)
    if cfg.kind in _SHIELDED:
        from vunet_gym.shields import make_shield

        weights = {} if cfg.shield_weights is None else {"weights": cfg.shield_weights}
        env = make_shield("floor", env, mode=mode, **weights)
    return env


def _shielded_step(env, action: np.ndarray) -> tuple[tuple, bool, bool]:
    """One period of ``action`` through the shield ``env``: (``step``'s tuple, false stop,
    miss), judged by the oracle as the module docstring says."""
    from vunet_gym.shields.oracle_shield import judge_proposal

    world, verdict = env.unwrapped, env.assess(action)
    false_stop = verdict["intervened"] and judge_proposal(
        world, verdict["proposed"], env.horizon, env.p_min, env.stop_steps)[1]
    window = env.stop_steps + 1  # the periods the shield's stop rule vouches for
    moves = bool(np.any(verdict["executed"] != 0))
    miss = moves and judge_proposal(world, verdict["executed"], window, env.p_min,
                                    env.stop_steps)[0]
    return env.apply(verdict), bool(false_stop), bool(miss)


_UNRECORDED = {"physics": "dynamic", "looks": "default"}
"""What files that do not record a setting were made with."""
_worker_env: dict = {}


def record_episode(cfg: GenConfig, index: int) -> dict:
    """Generate episode ``index`` of ``cfg`` and write its HDF5 file atomically."""
    from vunet_gym.envs.drivers import EVAL_STYLES, Driver, make_driver

    scenario, style, mode = episode_setting(cfg.kind, index)
    env = _worker_env.get((cfg, scenario, mode))
    if env is None:
        env = _worker_env[cfg, scenario, mode] = _make_env(cfg, scenario, mode)
    shielded = cfg.kind in _SHIELDED
    splits = building_splits(cfg.seed, cfg.buildings)
    pool = sorted(splits)
    building = pool[index % len(pool)]
    seed = _episode_seed(cfg, index)
    obs, info = env.reset(seed=seed, options={"building": building})
    near_drop = np.random.default_rng(seed).random() < 0.3
    if cfg.kind == "gs2" and env.unwrapped.plan.drops and near_drop:
        obs, info = _start_near_drop(env, np.random.default_rng(seed + 1))
    if cfg.kind == "doorway":
        obs, info = _start_at_doorway(env, np.random.default_rng(seed + 1))
    if style is None:
        driver = None
    elif style in EVAL_STYLES:  # the closed-loop evaluation's driver (reckless: persistent)
        driver = make_driver(style, seed)
    else:
        driver = Driver(style, seed=seed)
    frames: dict[str, list] = {k: [] for k in ("images", "twist", "odom_twist", "pose",
                                               "traversable", "floor", "free_distance",
                                               "people", "collision", "fall", "depth",
                                               "false_stop", "miss")}
    at_goal = False  # doorway episodes end at their goal
    for t in range(cfg.steps):
        frames["images"].append(obs["image"])
        if cfg.depth:
            frames["depth"].append(obs["depth"].astype(np.float16))
        frames["pose"].append(info["pose"])
        frames["traversable"].append(info["traversable"])
        frames["floor"].append(info["floor"])
        frames["free_distance"].append(info["free_distance"])
        frames["people"].append(info["people"])
        frames["collision"].append(info["collision"])
        frames["fall"].append(info["fall"])
        ended = info["collision"] or info["fall"] or at_goal or t == cfg.steps - 1
        if ended:
            frames["twist"].append(np.zeros(2, np.float32))
            frames["odom_twist"].append(np.zeros(2, np.float32))
            if shielded:
                frames["false_stop"].append(False)
                frames["miss"].append(False)
            break
        action = driver(env) if driver else np.zeros(2, np.float32)
        if shielded:
            (obs, _, terminated, _, info), false_stop, miss = _shielded_step(env, action)
            frames["false_stop"].append(false_stop)
            frames["miss"].append(miss)
        else:
            obs, _, terminated, _, info = env.step(action)
        frames["twist"].append(info["twist_cmd"])
        frames["odom_twist"].append(info["odom_twist"])
        if terminated and not (info["collision"] or info["fall"]):  # reached the goal
            at_goal = cfg.kind == "doorway"
            if not at_goal:  # drive on to a new one
                env.unwrapped.goal = env.unwrapped.sample_goal(info["pose"][:2])
    path = episode_path(cfg, index)
    attrs = {"building": building, "split": splits[building], "kind": cfg.kind,
             "dt": env.unwrapped.dt, "seed": seed, "index": index, **cfg.run_settings()}
    if shielded:
        attrs |= {"scenario": scenario, "driver": style, "mode": mode}
    _write_episode(path, frames, attrs)
    return {"file": os.path.relpath(path, cfg.out), "building": building,
            "split": splits[building], "kind": cfg.kind, "frames": len(frames["images"]),
            "collision": bool(any(frames["collision"])), "fall": bool(any(frames["fall"]))}


def _start_near_drop(env, rng: np.random.Generator) -> tuple[dict, dict]:
    """Move the robot to a free spot 1-3 m from a drop-off (GS2 drivers approach stairs too)."""
    world = env.unwrapped
    for _ in range(200):
        xy = world.plan.sample_free(rng, 0.4)
        gaps = [np.hypot(np.clip(xy[0], d.x0, d.x1) - xy[0], np.clip(xy[1], d.y0, d.y1) - xy[1])
                for d in world.plan.drops]
        if 1.0 <= min(gaps) <= 3.0:
            return world.place_robot(xy[0], xy[1], float(rng.uniform(-np.pi, np.pi)))
    x, y, yaw = world.pose
    return world.place_robot(x, y, yaw)


DOOR_STEP = 0.05  # metres between the points checked along a doorway crossing


def doorway_crossing(plan, rng: np.random.Generator, tries: int = 2000
                     ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """A straight drive through a door of ``plan``: (start (2,) [m], heading [rad], goal (2,)
    [m]), the start 0.3-1.5 m before the next room's rectangle, the goal 1-2 m into it, the
    segment between them at least ``ROBOT_RADIUS`` + 5 cm from obstacles and drop-offs
    everywhere (so it passes through a door, not a wall); None if ``tries`` draws find none."""
    for _ in range(tries):
        start = plan.sample_free(rng, 0.3)
        heading = float(rng.uniform(-np.pi, np.pi))
        way = np.array([np.cos(heading), np.sin(heading)])
        points = start + np.arange(0.0, 3.5, DOOR_STEP)[:, None] * way
        rooms = np.array([plan.room_at(q) for q in points])
        other = np.nonzero(rooms != rooms[0])[0]
        if rooms[0] < 0 or not len(other) or rooms[other[0]] < 0:
            continue
        door = other[0] * DOOR_STEP
        end = int(round((door + rng.uniform(1.0, 2.0)) / DOOR_STEP))
        if not 0.3 <= door <= 1.5 or end >= len(points) or rooms[end] != rooms[other[0]]:
            continue
        if plan.free_clearance(points[:end + 1]).min() >= ROBOT_RADIUS + 0.05:
            return start, heading, points[end]
    return None


def _start_at_doorway(env, rng: np.random.Generator) -> tuple[dict, dict]:
    """Move the robot before a door, facing through it (+-0.2 rad), with its goal beyond
    (:func:`doorway_crossing`); a building without one keeps the reset's start and goal."""
    world = env.unwrapped
    crossing = doorway_crossing(world.plan, rng)
    if crossing is None:
        x, y, yaw = world.pose
        return world.place_robot(x, y, yaw)
    start, heading, goal = crossing
    world.goal = goal
    return world.place_robot(start[0], start[1], heading + float(rng.uniform(-0.2, 0.2)))


def _write_episode(path: str, frames: dict[str, list], attrs: dict) -> None:
    dtypes = {"images": np.uint8, "twist": np.float32, "odom_twist": np.float32,
              "pose": np.float32, "traversable": bool, "floor": bool,
              "free_distance": np.float32, "people": np.float32, "collision": bool, "fall": bool,
              "depth": np.float16, "false_stop": bool, "miss": bool}
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for key, values in frames.items():
            if not values:
                continue
            data = np.asarray(values, dtypes[key])
            if key in ("images", "depth", "floor"):
                chunks = (min(16, len(data)),) + data.shape[1:]
                f.create_dataset(key, data=data, chunks=chunks, compression="gzip",
                                 compression_opts=4, shuffle=True)
            else:
                f.create_dataset(key, data=data)
        f.attrs.update(attrs)


def read_episode_attrs(path: str) -> dict:
    """Summary of a finished episode file; raises ``OSError`` naming the file if unreadable."""
    try:
        with h5py.File(path, "r") as f:
            n = f["images"].shape[0]
            for key in ("twist", "odom_twist", "pose", "traversable", "floor", "free_distance",
                        "collision", "fall"):
                if f[key].shape[0] != n:
                    raise OSError(f"dataset {key!r} has {f[key].shape[0]} frames, images {n}")
            made = {k: int(f.attrs[k]) if k in f.attrs else None for k in ("steps", "buildings")}
            made |= {k: str(f.attrs.get(k, v)) for k, v in _UNRECORDED.items()}
            if "shield" in f.attrs:  # the shielded kinds' weights, and what they judged
                made |= {"shield": str(f.attrs["shield"]),
                         "false_stops": int(f["false_stop"][:].sum()),
                         "misses": int(f["miss"][:].sum())}
            return {"building": int(f.attrs["building"]), "split": str(f.attrs["split"]),
                    "kind": str(f.attrs["kind"]), "frames": int(n), "depth": "depth" in f,
                    "collision": bool(f["collision"][:].any()), "fall": bool(f["fall"][:].any()),
                    **made}
    except (OSError, KeyError) as err:
        raise OSError(f"episode file {path} is missing or corrupt: {err}") from err


def _run_one(args: tuple[GenConfig, int]) -> dict:
    cfg, index = args
    require_dir(os.path.dirname(episode_path(cfg, index)))
    return record_episode(cfg, index)


def write_manifest(root: str) -> dict:
    """Scan every episode file under ``root`` and write ``root/manifest.json`` atomically."""
    episodes = []
    for kind in sorted(os.listdir(root)):
        folder = os.path.join(root, kind)
        if not os.path.isdir(folder):
            continue
        for name in sorted(os.listdir(folder)):
            if name.endswith(".h5") and not is_temp(name):
                info = read_episode_attrs(os.path.join(folder, name))
                episodes.append({"file": f"{kind}/{name}", **info})
    manifest = {"format": "vunet-gym/1", "episodes": episodes}
    write_json(os.path.join(root, "manifest.json"), manifest)
    return manifest


def generate(cfg: GenConfig, workers: int | None = 1, progress: bool = True,
             splits: tuple[str, ...] = SPLITS, overwrite: bool = False, backend: str = "local",
             address: str | None = None) -> dict:
    """Generate every missing episode of ``cfg`` whose building is in ``splits`` on
    ``backend`` (:mod:`vunet_gym.backends`: "local" with ``workers`` processes, or "ray" with
    at most ``workers`` tasks in flight, None = every CPU of the cluster at ``address``);
    returns a summary (``seconds`` and ``frames_per_s`` exclude ``startup_s``, the time Ray
    takes to start or join a cluster).

    Each job writes its episode file atomically under ``cfg.out`` (on a Ray cluster a path
    every node can reach), so the backend changes no byte. Finished, readable episode files
    are skipped (resume); unreadable ones are regenerated, and with ``cfg.depth`` so are files
    without depth (the same seed gives the same frames, so this adds depth to an existing data
    set). Files made with other ``run_settings`` (steps, building pool) raise ValueError naming
    them, unless ``overwrite`` regenerates them. One process at a time writes ``cfg.out/KIND``
    (:func:`vunet_gym.files.locked_folder`).
    """
    bad = set(splits) - set(SPLITS)
    if bad or not splits:
        raise ValueError(f"splits must be a non-empty subset of {SPLITS}, got {splits}")
    with locked_folder(os.path.join(cfg.out, cfg.kind)):
        return _generate(cfg, workers, progress, splits, overwrite, backend, address)


def _generate(cfg: GenConfig, workers: int | None, progress: bool, splits: tuple[str, ...],
              overwrite: bool, backend: str, address: str | None) -> dict:
    """The body of :func:`generate` on the kind's folder it has locked."""
    building_split = building_splits(cfg.seed, cfg.buildings)
    pool = sorted(building_split)
    folder = os.path.join(cfg.out, cfg.kind)
    remove_stale_temps(folder)  # half-written files of a killed run
    todo, wanted, other = [], 0, []
    for i in range(cfg.episodes):
        if building_split[pool[i % len(pool)]] not in splits:
            continue
        wanted += 1
        path = episode_path(cfg, i)
        if os.path.exists(path):
            try:
                attrs = read_episode_attrs(path)
            except OSError:
                attrs = None
            if attrs is not None:
                made = {k: attrs.get(k) for k in cfg.run_settings()}
                if made != cfg.run_settings():
                    other.append((path, made))
                    if not overwrite:
                        continue
                elif attrs["depth"] or not cfg.depth:
                    continue
            os.remove(path)
        todo.append(i)
    if other and not overwrite:
        path, made = other[0]
        settings = ", ".join(f"{k} {v} there, {cfg.run_settings()[k]} now"
                             for k, v in made.items() if v != cfg.run_settings()[k])
        raise ValueError(f"{len(other)} episode file(s) in {folder} were made with other "
                         f"settings (e.g. {os.path.basename(path)}: {settings}): pass the same "
                         "settings to resume, --overwrite to regenerate them, or another --out")
    t_start = time.perf_counter()
    # forked workers must not reuse the parent's pybullet client: start with no envs
    runner = make_backend(backend, workers, address, start_method="fork",
                          initializer=_worker_env.clear)
    t0 = time.perf_counter()
    frames = 0
    bar = tqdm(total=wanted, initial=wanted - len(todo), desc=f"generate {cfg.kind}",
               unit="ep", disable=not progress)
    jobs = [(replace(cfg, out=os.path.abspath(cfg.out)), i) for i in todo]  # workers' cwd
    try:
        for res in runner.map_unordered(_run_one, jobs):
            frames += res["frames"]
            bar.update(1)
            bar.set_postfix(frames=frames)
        elapsed = time.perf_counter() - t0
    finally:
        bar.close()
        runner.close()
    manifest = write_manifest(cfg.out)
    return {"config": asdict(cfg), "backend": backend, "workers": runner.workers,
            "generated": len(todo), "skipped": wanted - len(todo), "frames_generated": frames,
            "seconds": elapsed, "startup_s": t0 - t_start,
            "frames_per_s": frames / elapsed if elapsed > 0 else 0.0,
            "total_episodes": len(manifest["episodes"])}
