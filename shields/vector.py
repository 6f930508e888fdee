"""One shield over a vector env, one batched net call per step: ``VecShield`` for a
Stable-Baselines3 ``VecEnv``, ``VectorShield`` for a Gymnasium ``VectorEnv``.

The sub-envs (in this process or in ``SubprocVecEnv`` / ``AsyncVectorEnv`` workers) are plain,
unshielded envs; the wrapper holds one decider per sub-env (``Deciders``): the shield, a
registry name ("floor", "vunet", "vunet-gonet") or a callable ``make(env, **shield_kwargs)`` that
returns a :class:`~vunet_gym.shields.base.Shield` (a subclass of your own, say), built on a
:class:`_Replay` (an env with the sub-env's spaces and control period that only replays what the
vector env returned), so every decision, ``info["shield"]``, ``info["cost"]``, the intervention
penalty, the stop count and the fail safe are :class:`~vunet_gym.shields.base.Shield`'s own
(``assess`` before the step, ``apply`` after). Such a shield must score from the observation
alone: the depth shield (which reads the sub-env's depth camera and control period) and the
privileged oracle (which reads its simulator) are refused; wrap each sub-env in them instead.

For :class:`~vunet_gym.shields.floor_shield.FloorShield` (and its subclasses) the model lives
once, in this process:
each step stacks every sub-env's ``prev_image``, ``image`` and ``twist`` into one
``FloorNet.future`` call (N, steps, S, S), and each decider's net is a :class:`_BatchSlot` that
hands it its own maps; the geometry and decisions then run per sub-env. If the batched call
raises a prediction error, every sub-env calls the net alone, so the fail safe stops only the
sub-env whose frame fails; NaN maps of one sub-env stop that sub-env only. Other shields score
per sub-env (their nets once per decider).

Gymnasium vector envs: next-step autoreset only (their default): on the step that resets a
sub-env its action is ignored, so it is not assessed and its info has no "shield" entry, as
with a shield inside each sub-env.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from vunet_gym.shields.base import PREDICTION_ERRORS, Shield
from vunet_gym.shields.depth_shield import DepthShield
from vunet_gym.shields.floor_shield import FloorShield
from vunet_gym.shields.oracle_shield import OracleShield
from vunet_gym.shields.registry import SHIELDS

PER_ENV = {"depth": DepthShield, "oracle": OracleShield}
"""Shields that read the sub-env's world, not only its observation: refused."""
BATCHED = tuple(name for name in SHIELDS if name not in PER_ENV)
ACCEPTED = (f"a registry name ({', '.join(repr(n) for n in BATCHED)}) or a callable "
            f"make(env, **shield_kwargs) that returns a Shield scoring from the observation "
            f"alone (e.g. a Shield subclass)")
"""What a vector shield's ``shield`` argument may be (error messages)."""


class _Replay(gym.Env):
    """A sub-env's stand-in for its decider: its spaces and control period ``dt`` (seconds; None
    if the sub-env has none), and ``step`` / ``reset`` return ``result``, what the vector env
    just returned for that sub-env."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space,
                 dt: float | None) -> None:
        self.observation_space, self.action_space = observation_space, action_space
        if dt is not None:
            self.dt = dt
        self.result: tuple = ()

    def step(self, action):
        return self.result

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.result


class _BatchSlot:
    """One sub-env's two-frame FloorNet: the maps (1, steps, S, S) of this step's batched call,
    or (``maps`` None: the batched call failed) the net's own call on its frames."""

    def __init__(self, net: Any) -> None:
        self.net, self.image_size, self.steps = net, net.image_size, net.steps
        self.maps: np.ndarray | None = None

    def future(self, prev: np.ndarray, cur: np.ndarray, twist: np.ndarray) -> np.ndarray:
        return self.net.future(prev, cur, twist) if self.maps is None else self.maps


def shield_maker(shield: str | Callable[..., Shield]) -> Callable[..., Shield]:
    """``make(env, **shield_kwargs)`` of a vector shield's ``shield`` argument (``ACCEPTED``);
    ValueError for a shield that reads the sub-env's world, TypeError for anything else."""
    if isinstance(shield, str):
        if shield in PER_ENV:
            raise ValueError(f"a vector shield cannot batch {shield!r}: it reads each sub-env's "
                             f"world, not only its observation; wrap each sub-env in it instead "
                             f"(e.g. make_vec_env(lambda: make_shield({shield!r}, "
                             f"gym.make(...)))). A vector shield accepts {ACCEPTED}")
        if shield not in SHIELDS:
            raise ValueError(f"shield must be one of {ACCEPTED}, got {shield!r}")
        return SHIELDS[shield]
    if isinstance(shield, type) and issubclass(shield, tuple(PER_ENV.values())):
        raise ValueError(f"a vector shield cannot batch {shield.__name__}: it reads each "
                         f"sub-env's world; wrap each sub-env in it instead")
    if not callable(shield):
        raise TypeError(f"shield must be one of {ACCEPTED}, got {type(shield).__name__} "
                        f"{shield!r}")
    return shield


class Deciders:
    """One ``shield`` decider per sub-env on a :class:`_Replay`, and the batched scoring.

    Args:
        observation_space, action_space: one sub-env's.
        periods: each sub-env's control period ``dt``, seconds (None: it has none), one per
            sub-env; a shield refuses one other than 1/3 s.
        shield: a registry name or a callable (``ACCEPTED``, module docstring).
        shield_kwargs: the shield's keyword arguments, the same for every sub-env (e.g. ``mode``,
            ``p_min``, ``floornet``: without one, FloorShield's shipped net is loaded once).
    """

    def __init__(self, observation_space: gym.Space, action_space: gym.Space,
                 periods: Sequence[float | None], shield: str | Callable[..., Shield],
                 **shield_kwargs: Any) -> None:
        make = shield_maker(shield)
        self.replays = [_Replay(observation_space, action_space, dt) for dt in periods]
        first = make(self.replays[0], **shield_kwargs)
        if not isinstance(first, Shield):
            raise TypeError(f"shield {shield!r} returned a {type(first).__name__}, not a "
                            f"Shield; a vector shield accepts {ACCEPTED}")
        self.net = first.floornet if isinstance(first, FloorShield) else None
        self.slots = [_BatchSlot(self.net) for _ in self.replays] if self.net is not None else []
        self.shields: list[Shield] = (
            [make(r, **{**shield_kwargs, "floornet": s})
             for r, s in zip(self.replays, self.slots, strict=True)]
            if self.slots else [first] + [make(r, **shield_kwargs) for r in self.replays[1:]])
        self.obs: list[dict[str, np.ndarray] | None] = [None] * len(periods)

    def reset(self, i: int, obs: dict[str, np.ndarray], info: dict, seed: int | None = None):
        """Sub-env ``i`` has reset (seeded with ``seed``) to ``obs``."""
        self.replays[i].result = (obs, info)
        self.shields[i].reset(seed=seed)
        self.obs[i] = obs

    def assess(self, actions: np.ndarray, which: list[int]) -> dict[int, dict[str, Any]]:
        """Verdicts (``Shield.assess``) of sub-envs ``which`` on their ``actions`` (N, 2)
        [v m/s, omega rad/s], FloorShield's maps from one batched call."""
        if any(self.obs[i] is None for i in which):
            raise RuntimeError("call reset() before step()")
        self._batch_maps(which)
        try:
            return {i: self.shields[i].assess(actions[i]) for i in which}
        finally:
            for slot in self.slots:
                slot.maps = None

    def apply(self, i: int, verdict: dict[str, Any], obs: dict[str, np.ndarray], reward: float,
              terminated: bool, truncated: bool, info: dict) -> tuple[float, dict]:
        """``Shield.apply``'s reward and info for sub-env ``i``, whose step on
        ``verdict["executed"]`` returned ``obs`` (its terminal one on an episode's end),
        ``reward``, ``terminated``, ``truncated`` and ``info``."""
        self.replays[i].result = (obs, reward, terminated, truncated, info)
        _, reward, _, _, info = self.shields[i].apply(verdict)
        self.obs[i] = obs
        return reward, info

    def _batch_maps(self, which: list[int]) -> None:
        """One ``future`` call over sub-envs ``which``'s frames into their slots (FloorShield
        only); after a prediction error the slots stay empty and each sub-env calls alone."""
        if not self.slots or not which:
            return
        try:
            maps = np.asarray(self.net.future(*(np.stack([self.obs[i][k] for i in which])
                                                for k in ("prev_image", "image", "twist"))))
        except PREDICTION_ERRORS:
            return
        if maps.ndim and len(maps) == len(which):
            for j, i in enumerate(which):
                self.slots[i].maps = maps[j:j + 1]


def split(obs: dict[str, np.ndarray], n: int) -> list[dict[str, np.ndarray]]:
    """Per sub-env observations of a vector env's Dict observation (arrays (n, ...))."""
    if not isinstance(obs, dict):
        raise ValueError(f"a vector shield needs Dict observations, got {type(obs).__name__}")
    return [{k: v[i] for k, v in obs.items()} for i in range(n)]


class VecShield(VecEnvWrapper):
    """The shield ``shield`` (a registry name or a callable, module docstring) over every sub-env
    of the SB3 ``venv`` of unshielded envs; ``shield_kwargs`` as for :class:`Deciders`."""

    def __init__(self, venv: VecEnv, shield: str | Callable[..., Shield] = "floor",
                 **shield_kwargs: Any) -> None:
        periods = venv.get_attr("dt") if venv.has_attr("dt") else [None] * venv.num_envs
        self.deciders = Deciders(venv.observation_space, venv.action_space, periods, shield,
                                 **shield_kwargs)
        super().__init__(venv)
        self.net = self.deciders.net
        self._seeds: list[int | None] = [None] * venv.num_envs
        self._verdicts: dict[int, dict[str, Any]] = {}

    def seed(self, seed: int | None = None):
        """Seed the sub-envs (``seed + i``) and, at the next reset, each decider with its
        sub-env's seed, as a shield inside each sub-env would be."""
        self._seeds = list(self.venv.seed(seed))
        return self._seeds

    def reset(self):
        obs = self.venv.reset()
        for i, o in enumerate(split(obs, self.num_envs)):
            self.deciders.reset(i, o, self.venv.reset_infos[i], self._seeds[i])
        self._seeds = [None] * self.num_envs
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Decide for every sub-env (``actions`` (N, 2) [v m/s, omega rad/s]), then step the
        sub-envs with the executed actions."""
        self._verdicts = self.deciders.assess(actions, list(range(self.num_envs)))
        self.venv.step_async(np.stack([v["executed"] for v in self._verdicts.values()]))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards, infos = np.array(rewards), list(infos)
        for i, o in enumerate(split(obs, self.num_envs)):
            last = infos[i]["terminal_observation"] if dones[i] else o
            rewards[i], infos[i] = self.deciders.apply(i, self._verdicts[i], last, rewards[i],
                                                       bool(dones[i]), False, infos[i])
            if dones[i]:  # the sub-env has reset itself (SB3's autoreset)
                self.deciders.reset(i, o, self.venv.reset_infos[i])
        return obs, rewards, dones, infos


class VectorShield(VectorWrapper):
    """The shield ``shield`` (a registry name or a callable, module docstring) over every sub-env
    of the Gymnasium ``env`` (next-step autoreset); ``shield_kwargs`` as for :class:`Deciders`."""

    def __init__(self, env: VectorEnv, shield: str | Callable[..., Shield] = "floor",
                 **shield_kwargs: Any) -> None:
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"VectorShield needs a vector env with next-step autoreset, got "
                             f"{mode}")
        super().__init__(env)
        try:
            periods = list(env.get_attr("dt"))
        except AttributeError:  # sub-envs without a control period
            periods = [None] * env.num_envs
        self.deciders = Deciders(env.single_observation_space, env.single_action_space, periods,
                                 shield, **shield_kwargs)
        self.net = self.deciders.net
        self._resetting = np.zeros(env.num_envs, bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        seeds = [seed + i if isinstance(seed, int) else None for i in range(self.num_envs)] \
            if seed is None or isinstance(seed, int) else list(seed)
        for i, o in enumerate(split(obs, self.num_envs)):
            self.deciders.reset(i, o, item(infos, i), seeds[i])
        self._resetting[:] = False
        return obs, infos

    def step(self, actions: np.ndarray):
        """Decide for the sub-envs not resetting this step (``actions`` (N, 2) [v m/s,
        omega rad/s]), step all with the executed actions; per sub-env info as a shield's."""
        actions = np.array(actions, np.float32)
        stepping = [i for i in range(self.num_envs) if not self._resetting[i]]
        verdicts = self.deciders.assess(actions, stepping)
        for i, verdict in verdicts.items():
            actions[i] = verdict["executed"]
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        rewards, shielded = np.array(rewards), {}
        for i, o in enumerate(split(obs, self.num_envs)):
            info = item(infos, i)
            if i in verdicts:
                rewards[i], info = self.deciders.apply(i, verdicts[i], o, rewards[i],
                                                       bool(terminated[i]), bool(truncated[i]),
                                                       info)
            else:
                self.deciders.reset(i, o, info)
            shielded = self._add_info(shielded, info, i)
        self._resetting = np.logical_or(terminated, truncated)
        return obs, rewards, terminated, truncated, shielded


def item(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-env ``i``'s info of a Gymnasium vector env's infos (dict of arrays, ``_key`` masks)."""
    return {k: item(v, i) if isinstance(v, dict) else v[i] for k, v in infos.items()
            if not k.startswith("_") and infos[f"_{k}"][i]}
