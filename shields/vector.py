"""``VecShield``: one shield over a Stable-Baselines3 ``VecEnv``, one batched net call per step.

The sub-envs (in this process or in ``SubprocVecEnv`` workers) are plain, unshielded envs; the
wrapper holds one decider per sub-env, the registry's shield built on a :class:`_Replay` (an env
with the sub-env's spaces that only replays what the vector env returned), so every decision,
``info["shield"]``, ``info["cost"]``, the intervention penalty, the stop count and the fail safe
are :class:`~vunet_gym.shields.base.Shield`'s own (``assess`` before the step, ``apply`` after).

For :class:`~vunet_gym.shields.floor_shield.FloorShield` the model lives once, in this process:
each step stacks every sub-env's ``prev_image``, ``image`` and ``twist`` into one
``FloorNet.future`` call (N, steps, S, S), and each decider's net is a :class:`_BatchSlot` that
hands it its own maps; the geometry and decisions then run per sub-env. If the batched call
raises a prediction error, every sub-env calls the net alone, so the fail safe stops only the
sub-env whose frame fails; NaN maps of one sub-env stop that sub-env only. Other shields score
per sub-env (their nets once per decider); the privileged oracle reads the sub-env's simulator
and is refused (wrap each sub-env in it instead).

Gymnasium vector envs (next-step autoreset, dict-of-arrays infos) are not supported.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from vunet_gym.shields.base import BUGS, PREDICTION_ERRORS, Shield
from vunet_gym.shields.floor_shield import FloorShield
from vunet_gym.shields.registry import SHIELDS

PRIVILEGED = ("oracle",)  # shields that read the sub-env's simulator, not its observation


class _Replay(gym.Env):
    """A sub-env's stand-in for its decider: its spaces, and ``step`` / ``reset`` return
    ``result``, what the vector env just returned for that sub-env."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space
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


class VecShield(VecEnvWrapper):
    """The shield ``shield`` (a registry name) over every sub-env of ``venv`` (module docstring).

    Args:
        venv: an SB3 ``VecEnv`` of unshielded envs with the shield's Dict observations.
        shield: a name in ``vunet_gym.shields.SHIELDS`` but the privileged "oracle".
        shield_kwargs: the shield's keyword arguments, the same for every sub-env (e.g. ``mode``,
            ``p_min``, ``floornet``: without one, FloorShield's shipped net is loaded once).
    """

    def __init__(self, venv: VecEnv, shield: str = "floor", **shield_kwargs: Any) -> None:
        if shield not in SHIELDS or shield in PRIVILEGED:
            raise ValueError(f"shield must be one of "
                             f"{tuple(s for s in SHIELDS if s not in PRIVILEGED)} (the oracle "
                             f"reads each sub-env's simulator: wrap the sub-envs in it), got "
                             f"{shield!r}")
        super().__init__(venv)
        make = SHIELDS[shield]
        self.replays = [_Replay(venv.observation_space, venv.action_space)
                        for _ in range(venv.num_envs)]
        first = make(self.replays[0], **shield_kwargs)
        self.net = first.floornet if isinstance(first, FloorShield) else None
        self.slots = [_BatchSlot(self.net) for _ in self.replays] if self.net is not None else []
        self.deciders: list[Shield] = (
            [make(r, **{**shield_kwargs, "floornet": s})
             for r, s in zip(self.replays, self.slots, strict=True)]
            if self.slots else [first] + [make(r, **shield_kwargs) for r in self.replays[1:]])
        self._obs: list[dict[str, np.ndarray]] = []
        self._seeds: list[int | None] = [None] * venv.num_envs
        self._verdicts: list[dict[str, Any]] = []

    def seed(self, seed: int | None = None):
        """Seed the sub-envs (``seed + i``) and, at the next reset, each decider with its
        sub-env's seed, as a shield inside each sub-env would be."""
        self._seeds = list(self.venv.seed(seed))
        return self._seeds

    def reset(self):
        obs = self.venv.reset()
        self._obs = self._split(obs)
        for i, decider in enumerate(self.deciders):
            self.replays[i].result = (self._obs[i], self.venv.reset_infos[i])
            decider.reset(seed=self._seeds[i])
        self._seeds = [None] * self.num_envs
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Decide for every sub-env (``actions`` (N, 2) [v m/s, omega rad/s]), then step the
        sub-envs with the executed actions."""
        if not self._obs:
            raise RuntimeError("call reset() before step()")
        self._batch_maps()
        try:
            self._verdicts = [d.assess(a) for d, a in zip(self.deciders, actions, strict=True)]
        finally:
            for slot in self.slots:
                slot.maps = None
        self.venv.step_async(np.stack([v["executed"] for v in self._verdicts]))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards, infos = np.array(rewards), list(infos)
        self._obs = self._split(obs)
        for i, (decider, verdict) in enumerate(zip(self.deciders, self._verdicts, strict=True)):
            last = infos[i]["terminal_observation"] if dones[i] else self._obs[i]
            self.replays[i].result = (last, rewards[i], bool(dones[i]), False, infos[i])
            _, rewards[i], _, _, infos[i] = decider.apply(verdict)
            if dones[i]:  # the sub-env has reset itself (SB3's autoreset)
                self.replays[i].result = (self._obs[i], self.venv.reset_infos[i])
                decider.reset()
        return obs, rewards, dones, infos

    def _batch_maps(self) -> None:
        """One ``future`` call over every sub-env's frames into the slots (FloorShield only);
        after a prediction error the slots stay empty and each sub-env calls alone."""
        if not self.slots:
            return
        try:
            maps = np.asarray(self.net.future(*(np.stack([o[k] for o in self._obs])
                                                for k in ("prev_image", "image", "twist"))))
        except BUGS:
            raise
        except PREDICTION_ERRORS:
            return
        if maps.ndim and len(maps) == self.num_envs:
            for i, slot in enumerate(self.slots):
                slot.maps = maps[i:i + 1]

    def _split(self, obs: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
        """Per sub-env observations of the vector env's Dict observation (arrays (N, ...))."""
        if not isinstance(obs, dict):
            raise ValueError(f"VecShield needs Dict observations, got {type(obs).__name__}")
        return [{k: v[i] for k, v in obs.items()} for i in range(self.num_envs)]
