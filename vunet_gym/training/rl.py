"""``vunet-gym train-rl``: Stable-Baselines3 PPO on goal reaching, with a shield in the loop.

Wrapping order: ``PolicyObservation(Shield(TimeLimit(env)))`` in each of ``envs`` sub-envs of a
``DummyVecEnv``; with ``batched``, ``VecPolicyObservation(VecShield(DummyVecEnv(
PolicyObservation(TimeLimit(env), keep=True))))``: one shield over the vector env, one batched
model call per step (``vunet_gym.shields.vector``), the same decisions. With ``subproc`` a
``SubprocVecEnv`` (one worker process per sub-env) replaces the ``DummyVecEnv``. The shield sees the
camera (the env's full observation); the policy sees a small vector built outside the shield
(``PolicyObservation``): goal distance and bearing, the measured twist and a coarse range scan
from the forward depth image. The task is the env's own reward (progress to the goal, a time
penalty, -10 on a collision or fall, +10 at the goal) minus the shield's optional intervention
penalty.

PPO-Lag (``lagrangian``, the safe-RL baseline, after OmniSafe's PPO-Lag on SB3): the reward is
also penalised by lambda * cost per step (``VecCostPenalty``), and after each rollout lambda <-
max(0, lambda + ``lambda_lr`` * (mean cost of the episodes that ended in it - ``cost_limit``))
(unchanged when none ended); the rollout was collected under the previous lambda.

Per run, under ``OUT/<run>/`` (``run_name``: the shield, ``-lagrangian`` for PPO-Lag,
``-penalty<p>`` for an intervention penalty, and the seed, e.g. ``floor-seed0``,
``floor-penalty0.1-seed0``):
``log.csv`` (one row per episode: ``timesteps``, ``episode``, ``return`` (the reward trained on,
penalties included), ``length``, ``success``, ``cost`` (collisions + falls),
``cumulative_cost``, ``interventions``, ``failures`` (shield fail-safe stops), ``lambda`` (PPO-Lag's
multiplier at the episode's end, 0 without)), ``tb/`` (TensorBoard: PPO's losses and, per
rollout, the means of its ended episodes and lambda, and the held-out evaluations),
``eval.csv`` (``timesteps``, ``success_rate``, ``cost_per_episode``, ``episodes``: the
deterministic policy on held-out buildings every ``eval_every`` steps and at each run's end),
``summary.json`` (written at the run's end: totals, the last evaluation, ``seconds``, the run's wall
time over every invocation, evaluations included, and ``steps_per_s`` over it; rerunning a finished
run changes nothing) and the checkpoint, written at the first rollout start (after PPO's update)
past each ``checkpoint_every`` steps; rerunning the same command resumes from it. The checkpoint is
``model-<timesteps>.zip`` plus ``state.json`` (rows, cumulative cost, lambda, wall time), which
names that file and its SHA-256: the model is written first under its own name, then ``state.json``
atomically, then older models are deleted, so a kill at any point leaves a state and the model it
names. On resume the model's digest must match (``PPO.load`` unpickles, so only a file this code
wrote for this state is loaded). After each run, ``OUT/train_rl.png``, ``.md`` and ``.json`` (every
finished run under OUT, by method and seed: :mod:`vunet_gym.training.rl_report`) are rewritten.

A run is deterministic for a given seed when not interrupted (a resumed run continues from
the checkpoint with freshly reset episodes, seeded by ``seed`` plus the checkpoint's timesteps,
so it does not replay the start's). One process at a time trains a run: its folder is locked
(:func:`vunet_gym.files.locked_folder`), and a resume's settings must match its checkpoint's,
checked before anything is built (``config.json`` holds the settings of the latest invocation
not refused).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper
from tqdm import tqdm

from vunet_gym.datasets.splits import split_buildings
from vunet_gym.envs.constants import V_MAX, W_MAX
from vunet_gym.envs.registration import SCENARIOS
from vunet_gym.files import atomic_path, locked_folder, write_json, write_text
from vunet_gym.training.rl_report import compare_runs

STATE_FILE = "state.json"
SCAN_BINS = 8
SCAN_RANGE = 4.5  # metres, the depth camera's range
GOAL_SCALE = 5.0  # metres: goal distances are divided by this
POLICY = "policy"  # the policy's entry of a kept observation (PolicyObservation(keep=True))


class PolicyObservation(gym.ObservationWrapper):
    """The policy's observation (5 + ``SCAN_BINS``,) float32 in [-2, 2]: goal distance / 5 m,
    sin and cos of the goal bearing, v / V_MAX (0.5 m/s), omega / W_MAX (1 rad/s), and the nearest
    obstacle in each of ``SCAN_BINS`` bearing sectors of the depth camera (left to right, metres
    / 4.5, 1 = nothing within range, 0 = too close to see). Needs the env's ``depth``. With
    ``keep``, the env's Dict observation plus this vector as ``POLICY`` (for a vector shield)."""

    def __init__(self, env: gym.Env, keep: bool = False) -> None:
        super().__init__(env)
        if "depth" not in env.observation_space.spaces:
            raise ValueError("PolicyObservation needs the depth observation: make the env with "
                             "depth=True")
        fov = env.unwrapped.camera.depth_fov_deg
        self._fov = fov
        self._edges = np.linspace(np.radians(fov[0]) / 2, -np.radians(fov[0]) / 2, SCAN_BINS + 1)
        box = spaces.Box(-2.0, 2.0, (5 + SCAN_BINS,), np.float32)
        self.keep = keep
        self.observation_space = spaces.Dict({**env.observation_space.spaces, POLICY: box}) \
            if keep else box

    def observation(self, obs: dict[str, np.ndarray]) -> np.ndarray | dict[str, np.ndarray]:
        from vunet_gym.shields.depth_shield import depth_points

        dist, bearing = (float(x) for x in obs["goal"])
        v, w = (float(x) for x in obs["twist"])
        scan = np.ones(SCAN_BINS)
        points, blind = depth_points(obs["depth"], self._fov)
        if blind:
            scan[:] = 0.0
        elif len(points):
            angle = np.arctan2(points[:, 1], points[:, 0])
            sector = np.clip(np.searchsorted(-self._edges, -angle) - 1, 0, SCAN_BINS - 1)
            r = np.linalg.norm(points, axis=1) / SCAN_RANGE
            np.minimum.at(scan, sector, np.minimum(r, 1.0))
        head = [min(dist / GOAL_SCALE, 2.0), np.sin(bearing), np.cos(bearing), v / V_MAX,
                w / W_MAX]
        vector = np.clip(np.concatenate([head, scan]), -2.0, 2.0).astype(np.float32)
        return {**obs, POLICY: vector} if self.keep else vector


class VecPolicyObservation(VecEnvWrapper):
    """The ``POLICY`` entry of a vector env of ``PolicyObservation(keep=True)`` sub-envs, also in
    ``info["terminal_observation"]``."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv, observation_space=venv.observation_space[POLICY])

    def reset(self) -> np.ndarray:
        return self.venv.reset()[POLICY]

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = info["terminal_observation"][POLICY]
        return obs[POLICY], rewards, dones, infos


class VecCostPenalty(VecEnvWrapper):
    """PPO-Lag's reward: reward - ``lam`` * ``info["cost"]`` per sub-env step; :meth:`update`
    moves ``lam`` toward the cost limit after a rollout (module docstring)."""

    def __init__(self, venv: VecEnv, cost_limit: float, lambda_lr: float, lam: float) -> None:
        super().__init__(venv)
        self.cost_limit, self.lambda_lr, self.lam = cost_limit, lambda_lr, lam

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        cost = np.array([info.get("cost", 0.0) for info in infos])
        return obs, (rewards - self.lam * cost).astype(rewards.dtype), dones, infos

    def update(self, episode_costs: list[float]) -> float:
        """lambda <- max(0, lambda + lr * (mean(``episode_costs``) - limit)), unchanged when
        no episode ended; returns it."""
        if episode_costs:
            self.lam = max(0.0, self.lam + self.lambda_lr * (np.mean(episode_costs)
                                                             - self.cost_limit))
        return self.lam


@dataclass(frozen=True)
class RLConfig:
    """One training run."""

    shield: str = "none"
    steps: int = 8000
    out: str = "out/rl"
    seed: int = 0
    scenario: str = "Static"
    buildings: tuple[int, ...] | None = None  # None = the "train" split of the default data sets
    mode: str = "multipath"
    p_min: float | None = None  # the shield's threshold; None = its own (registry.default_p_min)
    intervention_penalty: float = 0.0
    stop_turn: float = 0.0  # rad/s: the least turn on the spot of the shield's stops (Shield)
    goal_distance: tuple[float, float] = (1.5, 4.0)  # metres
    max_episode_steps: int = 150
    n_steps: int = 512
    batch_size: int = 64
    checkpoint_every: int = 1024
    eval_episodes: int = 10
    eval_every: int = 0  # timesteps between held-out evaluations (0: only at the run's end)
    envs: int = 1  # sub-envs of the vector env; a rollout is n_steps * envs steps
    batched: bool = False  # one vector shield (one model call per step) over the sub-envs
    subproc: bool = False  # each sub-env in its own process (SubprocVecEnv): the same episodes
    lagrangian: bool = False  # PPO-Lag (module docstring)
    cost_limit: float = 0.0  # PPO-Lag: target mean cost (collisions + falls) per episode
    lambda_lr: float = 0.05  # PPO-Lag: the multiplier's step per unit of excess cost
    physics: str = "kinematic"  # the world's physics (WorldEnv config "physics")


def method_name(cfg: RLConfig) -> str:
    """What a run compares: the shield, with ``-lagrangian`` for PPO-Lag, ``-penalty<p>`` for a
    nonzero intervention penalty and ``-turn<w>`` for a nonzero stop turn."""
    name = f"{cfg.shield}-lagrangian" if cfg.lagrangian else cfg.shield
    name = f"{name}-penalty{cfg.intervention_penalty:g}" if cfg.intervention_penalty else name
    return f"{name}-turn{cfg.stop_turn:g}" if cfg.stop_turn else name


def run_name(cfg: RLConfig) -> str:
    """The run's folder under ``cfg.out``: ``<method>-seed<seed>``."""
    return f"{method_name(cfg)}-seed{cfg.seed}"


def make_task_env(cfg: RLConfig, split: str = "train") -> gym.Env:
    """The unshielded goal-reaching env of ``cfg`` (depth and, for a shield, camera observations;
    episodes of ``max_episode_steps``), on ``cfg.buildings`` or else the ``split`` buildings of
    the default data sets. The camera is rendered only for a shield that reads it (not for
    none, depth or oracle: ``shields.registry.CAMERA_FREE``)."""
    from vunet_gym.shields.registry import CAMERA_FREE

    buildings = list(cfg.buildings) if cfg.buildings else split_buildings(split)
    image_view = None if cfg.shield in CAMERA_FREE else "fisheye"
    return gym.make(SCENARIOS[cfg.scenario], buildings=buildings, depth=True,
                    image_view=image_view, physics=cfg.physics,
                    goal_distance=tuple(cfg.goal_distance),
                    max_episode_steps=cfg.max_episode_steps)


def shield_kwargs(cfg: RLConfig, seed_offset: int = 0) -> dict[str, Any]:
    """The keyword arguments of ``cfg``'s shield."""
    return {"mode": cfg.mode, "intervention_penalty": cfg.intervention_penalty,
            "stop_turn": cfg.stop_turn, "seed": cfg.seed + seed_offset,
            **({} if cfg.p_min is None else {"p_min": cfg.p_min})}


def make_rl_env(cfg: RLConfig, split: str = "train", seed_offset: int = 0) -> gym.Env:
    """The shielded goal-reaching env of ``cfg`` with the policy's observation, on
    ``cfg.buildings`` or else the ``split`` buildings of the default data sets."""
    from vunet_gym.shields import make_shield

    kwargs = {} if cfg.shield == "none" else shield_kwargs(cfg, seed_offset)
    return PolicyObservation(make_shield(cfg.shield, make_task_env(cfg, split), **kwargs))


def make_training_venv(cfg: RLConfig) -> VecEnv:
    """The vector env PPO trains on: ``cfg.envs`` sub-envs shielded one by one or (``batched``)
    by one ``VecShield`` in this process (module docstring); with ``subproc`` the sub-envs (and
    per-env shields) step in worker processes, one each."""
    vector = SubprocVecEnv if cfg.subproc else DummyVecEnv
    if not cfg.batched:
        return vector([partial(make_rl_env, cfg)] * cfg.envs)
    if cfg.shield == "none":
        raise ValueError("batched needs a shield (--shield), got 'none'")
    from vunet_gym.shields.vector import VecShield

    sub_envs = vector([partial(_kept_task_env, cfg)] * cfg.envs)
    return VecPolicyObservation(VecShield(sub_envs, cfg.shield, **shield_kwargs(cfg)))


def _kept_task_env(cfg: RLConfig) -> gym.Env:
    return PolicyObservation(make_task_env(cfg), keep=True)


class EpisodeLogger(BaseCallback):
    """Appends one row per finished episode (return, success, cost, interventions, lambda) to
    ``rows`` and keeps the cumulative cost in ``self.cumulative``; after each rollout updates
    PPO-Lag's ``penalty`` (if any) from the episodes that ended in it and records their means
    and lambda for TensorBoard."""

    def __init__(self, rows: list[dict[str, Any]], cumulative: float,
                 penalty: VecCostPenalty | None = None) -> None:
        super().__init__()
        self.rows, self.cumulative, self.penalty = rows, cumulative, penalty
        self._first = len(rows)

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._ret, self._len = np.zeros(n), np.zeros(n, int)
        self._cost, self._int, self._fail = np.zeros(n), np.zeros(n, int), np.zeros(n, int)

    def _on_step(self) -> bool:
        # as float32, PPO's rollout buffer's (a SubprocVecEnv hands float64 rewards over)
        rewards = np.asarray(self.locals["rewards"], np.float32)
        dones = self.locals["dones"]
        for i, info in enumerate(self.locals["infos"]):
            self._ret[i] += rewards[i]
            self._len[i] += 1
            self._cost[i] += info.get("cost", 0.0)
            self._int[i] += bool(info.get("shield", {}).get("intervened", False))
            self._fail[i] += bool(info.get("shield", {}).get("failure", ""))
            if dones[i]:
                self.cumulative += self._cost[i]
                self.rows.append({"timesteps": int(self.num_timesteps),
                                  "episode": len(self.rows) + 1, "return": float(self._ret[i]),
                                  "length": int(self._len[i]),
                                  "success": bool(info.get("success", False)),
                                  "cost": float(self._cost[i]),
                                  "cumulative_cost": float(self.cumulative),
                                  "interventions": int(self._int[i]),
                                  "failures": int(self._fail[i]),
                                  "lambda": self.penalty.lam if self.penalty else 0.0})
                self._ret[i] = self._len[i] = self._cost[i] = self._int[i] = self._fail[i] = 0
        return True

    def _on_rollout_start(self) -> None:
        self._first = len(self.rows)

    def _on_rollout_end(self) -> None:
        ended = self.rows[self._first:]
        if self.penalty is not None:
            self.logger.record("safety/lambda", self.penalty.update([r["cost"] for r in ended]))
        self.logger.record("episodes/cumulative_cost", self.cumulative)
        for key in ("return", "success", "cost", "interventions") if ended else ():
            self.logger.record(f"episodes/{key}", float(np.mean([r[key] for r in ended])))


class Progress(BaseCallback):
    """A tqdm bar over the run's timesteps, with the latest cumulative cost."""

    def __init__(self, total: int, start: int, logger: EpisodeLogger, desc: str) -> None:
        super().__init__()
        self.bar = tqdm(total=total, initial=start, desc=desc, unit="step")
        self.episodes = logger

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        self.bar.set_postfix(cost=int(self.episodes.cumulative), episodes=len(self.episodes.rows),
                             refresh=False)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class Every(BaseCallback):
    """Calls ``fn()`` at the first rollout start (after PPO's update on the rollouts before)
    past each multiple of ``every`` timesteps."""

    def __init__(self, every: int, fn) -> None:
        super().__init__()
        self.every, self.fn = every, fn

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps // self.every

    def _on_rollout_start(self) -> None:
        if self.num_timesteps // self.every > self._last:
            self._last = self.num_timesteps // self.every
            self.fn()

    def _on_step(self) -> bool:
        return True


RESUMABLE = ("steps", "eval_episodes", "eval_every", "batched", "subproc", "out")
"""What may change on resume (``batched`` makes the same decisions and ``subproc`` steps the same
sub-envs elsewhere; ``out`` may be spelt another way or moved: the run's folder is the run)."""
LOG_FIELDS = ["timesteps", "episode", "return", "length", "success", "cost", "cumulative_cost",
              "interventions", "failures", "lambda"]
EVAL_FIELDS = ["timesteps", "success_rate", "cost_per_episode", "episodes"]


def _run_key(config: dict[str, Any]) -> dict[str, Any]:
    """What must match to resume a run: the config less ``RESUMABLE`` as JSON keeps it (tuples
    as lists), options added since it was made at their defaults."""
    made = {**asdict(RLConfig()), **config}
    return json.loads(json.dumps({k: v for k, v in made.items() if k not in RESUMABLE}))  # as saved


def check_resume(cfg: RLConfig, made: dict[str, Any], run_dir: str) -> None:
    """ValueError naming the keys that differ unless the checkpoint's config ``made`` is
    ``cfg``'s run but for ``RESUMABLE``."""
    theirs, mine = _run_key(made), _run_key(asdict(cfg))
    differ = sorted(k for k in theirs.keys() | mine.keys() if theirs.get(k) != mine.get(k))
    if differ:
        raise ValueError(
            f"{run_dir} holds a run made with other settings: "
            + ", ".join(f"{k}={theirs.get(k)!r} (now {mine.get(k)!r})" for k in differ)
            + f"; use another --out (only {', '.join(RESUMABLE)} may change on resume)")


def _write_csv(path: str, rows: list[dict[str, Any]], fields: list[str]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, buf.getvalue())


def _sha256(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def save_checkpoint(model: PPO, run_dir: str, state: dict[str, Any]) -> str:
    """Write ``model-<timesteps>.zip``, then ``state.json`` (``state`` plus the model's file
    name and SHA-256) atomically, then delete older models; returns the model's path."""
    name = f"model-{model.num_timesteps}.zip"
    path = os.path.join(run_dir, name)
    with atomic_path(path) as tmp:
        model.save(tmp)
    write_json(os.path.join(run_dir, STATE_FILE),
               {**state, "model": name, "model_sha256": _sha256(path)})
    for old in os.listdir(run_dir):
        if old.startswith("model-") and old.endswith(".zip") and old != name:
            os.remove(os.path.join(run_dir, old))
    return path


def load_checkpoint(run_dir: str) -> tuple[dict[str, Any], str] | None:
    """(state, model path) of the run in ``run_dir``, None if it has no checkpoint. Raises
    ValueError if the model is missing or its SHA-256 is not the one ``state.json`` records:
    nothing but the model this code saved for that state is unpickled."""
    state_path = os.path.join(run_dir, STATE_FILE)
    if not os.path.exists(state_path):
        return None
    with open(state_path) as f:
        state = json.load(f)
    if "model" not in state or "model_sha256" not in state:
        raise ValueError(f"{state_path} names no model and digest (not a vunet-gym train-rl "
                         "checkpoint, or an older one): use another --out")
    path = os.path.join(run_dir, os.path.basename(state["model"]))
    if not os.path.isfile(path) or _sha256(path) != state["model_sha256"]:
        raise ValueError(f"{path} is missing or is not the model {state_path} records "
                         "(SHA-256 mismatch); it is not loaded: use another --out")
    return state, path


def evaluate_policy(model, cfg: RLConfig, episodes: int) -> dict[str, float]:
    """Deterministic policy on held-out buildings (or ``cfg.buildings``) with the run's shield:
    success rate and cost per episode."""
    env = make_rl_env(cfg, split="test", seed_offset=10_000)
    successes, costs = [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=10_000 + 1000 * cfg.seed + i)
            done, cost, info = False, 0.0, {}
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = env.step(action)
                cost += info.get("cost", 0.0)
                done = terminated or truncated
            successes.append(bool(info.get("success", False)))
            costs.append(cost)
    finally:
        env.close()
    return {"success_rate": float(np.mean(successes)) if successes else 0.0,
            "cost_per_episode": float(np.mean(costs)) if costs else 0.0,
            "episodes": episodes}


def train_rl(cfg: RLConfig, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) one PPO run; returns its summary (also ``OUT/<run>/summary.json``)."""
    if cfg.scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {tuple(SCENARIOS)}, got {cfg.scenario!r}")
    if cfg.envs < 1 or cfg.eval_every < 0:
        raise ValueError(f"need envs >= 1 and eval_every >= 0, got {cfg.envs}, {cfg.eval_every}")
    if cfg.cost_limit < 0.0 or cfg.lambda_lr < 0.0:
        raise ValueError(f"cost_limit and lambda_lr must be >= 0, got {cfg.cost_limit}, "
                         f"{cfg.lambda_lr}")
    run_dir = os.path.join(cfg.out, run_name(cfg))
    with locked_folder(run_dir):
        return _train(cfg, run_dir, progress)


def _train(cfg: RLConfig, run_dir: str, progress: bool) -> dict[str, Any]:
    """The body of :func:`train_rl` on the run folder ``run_dir`` it has claimed."""
    rows: list[dict[str, Any]] = []
    evals: list[dict[str, Any]] = []
    cumulative, seconds_before = 0.0, 0.0
    checkpoint_found = load_checkpoint(run_dir)
    if checkpoint_found is not None:  # before anything is built
        check_resume(cfg, checkpoint_found[0]["config"], run_dir)
    # this invocation's settings (a run killed before its first checkpoint takes new ones)
    write_json(os.path.join(run_dir, "config.json"), asdict(cfg))
    venv = make_training_venv(cfg)
    penalty = None
    if cfg.lagrangian:
        venv = penalty = VecCostPenalty(venv, cfg.cost_limit, cfg.lambda_lr, lam=0.0)
    tensorboard = os.path.join(run_dir, "tb")
    if checkpoint_found is not None:
        state, model_path = checkpoint_found
        rows, cumulative, evals = state["rows"], state["cumulative_cost"], state.get("evals", [])
        seconds_before = state.get("seconds", 0.0)
        for row in rows:
            row.setdefault("lambda", 0.0)  # rows logged before PPO-Lag existed
        if penalty is not None:
            penalty.lam = state["lambda"]
        model = PPO.load(model_path, env=venv, device="cpu", tensorboard_log=tensorboard)
        # torch, numpy and the envs: fresh episodes, not the start's again
        model.set_random_seed(cfg.seed + model.num_timesteps)
    else:
        venv.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                    seed=cfg.seed, device="cpu", verbose=0, tensorboard_log=tensorboard)
    logger = EpisodeLogger(rows, cumulative, penalty)

    def seconds() -> float:
        """Wall time of the run so far, over every invocation (checkpoints keep it)."""
        return seconds_before + time.perf_counter() - start

    def checkpoint() -> None:
        save_checkpoint(model, run_dir, {"config": asdict(cfg),
                                         "timesteps": model.num_timesteps, "rows": rows,
                                         "cumulative_cost": logger.cumulative,
                                         "lambda": penalty.lam if penalty else 0.0,
                                         "evals": evals, "seconds": seconds()})
        _write_csv(os.path.join(run_dir, "log.csv"), rows, LOG_FIELDS)
        _write_csv(os.path.join(run_dir, "eval.csv"), evals, EVAL_FIELDS)

    def evaluate(during_training: bool) -> dict[str, Any]:
        """The held-out evaluation now, appended to ``evals`` (and, during training, to
        TensorBoard with the iteration's logs)."""
        result = {"timesteps": int(model.num_timesteps),
                  **evaluate_policy(model, cfg, cfg.eval_episodes)}
        evals.append(result)
        for key in ("success_rate", "cost_per_episode") if during_training else ():
            model.logger.record(f"eval/{key}", result[key])
        return result

    start = time.perf_counter()
    remaining = cfg.steps - model.num_timesteps
    summary_path = os.path.join(run_dir, "summary.json")
    if remaining <= 0 and evals and evals[-1]["timesteps"] == model.num_timesteps \
            and os.path.exists(summary_path):  # a rerun of a finished run changes nothing
        venv.close()
        with open(summary_path) as f:
            return json.load(f)
    try:
        if remaining > 0:
            if os.path.exists(summary_path):  # a finished run extended: not finished until done
                os.remove(summary_path)
            callbacks = [logger, Every(cfg.checkpoint_every, checkpoint)]
            if cfg.eval_every:  # before the checkpoint, which then keeps it
                callbacks.insert(1, Every(cfg.eval_every, partial(evaluate, True)))
            if progress:
                rollout = cfg.n_steps * cfg.envs  # PPO stops at the end of a rollout
                total = -(-cfg.steps // rollout) * rollout
                callbacks.append(Progress(total, model.num_timesteps, logger,
                                          f"PPO {run_name(cfg)}"))
            model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=False,
                        tb_log_name="ppo")
        done = evals and evals[-1]["timesteps"] == model.num_timesteps  # killed after its eval
        final = evals[-1] if done else evaluate(False)
        checkpoint()
    finally:
        venv.close()
    recent = rows[-max(len(rows) // 5, 1):]
    summary = {
        "shield": cfg.shield, "run": run_name(cfg), "scenario": cfg.scenario, "seed": cfg.seed,
        "timesteps": int(model.num_timesteps), "episodes": len(rows),
        "cumulative_cost": logger.cumulative, "lambda": penalty.lam if penalty else 0.0,
        "training_success_rate_last_20pct": float(np.mean([r["success"] for r in recent]))
        if rows else 0.0,
        "seconds": seconds(),
        "steps_per_s": model.num_timesteps / seconds() if seconds() > 0 else None,
        "eval": final,
    }
    write_json(summary_path, summary)
    compare_runs(cfg.out)
    return summary
