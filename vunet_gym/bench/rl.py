"""``vunet-gym bench rl``: env-steps/s of the training vector env, unshielded, shielded per
sub-env and batch-shielded (one ``VecShield``), in one run on the same sub-envs."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from vunet_gym.models.cpu import cpu_isa, cpu_model
from vunet_gym.shields.registry import make_shield
from vunet_gym.shields.vector import VecShield
from vunet_gym.training.rl import RLConfig, make_task_env, shield_kwargs


def steps_per_s(venv: VecEnv, actions: np.ndarray, seed: int) -> float:
    """Env-steps/s (sub-env steps, all sub-envs) of ``venv`` over ``actions`` (T, N, 2), after
    a seeded reset and one untimed step."""
    venv.seed(seed)
    venv.reset()
    venv.step(actions[0])
    start = time.perf_counter()
    for a in actions[1:]:
        venv.step(a)
    return (len(actions) - 1) * venv.num_envs / (time.perf_counter() - start)


def vectorize(envs: list) -> DummyVecEnv:
    """A DummyVecEnv over envs already made."""
    return DummyVecEnv([lambda e=e: e for e in envs])


def bench_rl(envs: int = 8, steps: int = 30, shield: str = "floor", seed: int = 0,
             **kwargs: Any) -> dict[str, Any]:
    """Time ``steps`` vector steps of train-rl's env (``RLConfig`` defaults, DummyVecEnv of
    ``envs`` sub-envs, seeded random commands v in [0, 0.5] m/s, omega in [-1, 1] rad/s)
    unshielded, with one ``shield`` per sub-env and with one batched ``VecShield``, all on the
    same sub-envs (which render the camera the shield needs), unshielded on envs without the
    camera, as an unshielded train-rl run has them (``camera_free``), and unshielded on the same
    envs with the 240 Hz dynamic physics (``dynamic``, the reference of the default kinematic
    one); ``kwargs`` go to the shield (e.g. ``floornet``; a batched floor shield's net is shared
    with the per-env shields). Returns ``envs``, ``steps``, ``shield``, ``<name>_steps_per_s``
    for each name above, ``batched_vs_unshielded``, ``batched_vs_camera_free``,
    ``batched_vs_shielded``, ``physics_speedup`` (unshielded over dynamic), ``cpu``, ``isa``,
    ``threads``."""
    if envs < 1 or steps < 2:
        raise ValueError(f"need envs >= 1 and steps >= 2, got envs={envs}, steps={steps}")
    cfg = RLConfig(shield=shield, seed=seed)
    raw, bare, dynamic = [], [], []
    try:
        for _ in range(envs):
            raw.append(make_task_env(cfg))
            bare.append(make_task_env(RLConfig(shield="none", seed=seed)))
            dynamic.append(make_task_env(RLConfig(shield=shield, seed=seed, physics="dynamic")))
        plain = vectorize(raw)
        args = {**shield_kwargs(cfg), **kwargs}
        batched = VecShield(plain, shield, **args)
        if batched.net is not None:
            args["floornet"] = batched.net
        per_env = vectorize([make_shield(shield, e, **args) for e in raw])
        rng = np.random.default_rng(seed)
        actions = np.stack([rng.uniform(0.0, 0.5, (steps, envs)),
                            rng.uniform(-1.0, 1.0, (steps, envs))], axis=-1).astype(np.float32)
        rates = {name: steps_per_s(venv, actions, seed) for name, venv in
                 (("unshielded", plain), ("shielded", per_env), ("batched", batched),
                  ("camera_free", vectorize(bare)), ("dynamic", vectorize(dynamic)))}
    finally:
        for env in raw + bare + dynamic:
            env.close()
    return {"envs": envs, "steps": steps, "shield": shield,
            **{f"{name}_steps_per_s": rate for name, rate in rates.items()},
            "batched_vs_unshielded": rates["batched"] / rates["unshielded"],
            "batched_vs_camera_free": rates["batched"] / rates["camera_free"],
            "batched_vs_shielded": rates["batched"] / rates["shielded"],
            "physics_speedup": rates["unshielded"] / rates["dynamic"],
            "cpu": cpu_model(), "isa": cpu_isa(), "threads": torch.get_num_threads()}


def format_bench_rl(r: dict[str, Any]) -> str:
    """The result of :func:`bench_rl` for a person."""
    return (f"{r['envs']} sub-envs, {r['steps']} steps, shield {r['shield']}, {r['cpu']} "
            f"({r['isa']}), {r['threads']} torch thread(s):\n"
            f"  unshielded      {r['unshielded_steps_per_s']:.1f} env-steps/s "
            f"({r['camera_free_steps_per_s']:.1f} without the camera; "
            f"{r['dynamic_steps_per_s']:.1f} with the dynamic physics, "
            f"x{r['physics_speedup']:.2f})\n"
            f"  shield per env  {r['shielded_steps_per_s']:.1f} env-steps/s\n"
            f"  batched shield  {r['batched_steps_per_s']:.1f} env-steps/s "
            f"({r['batched_vs_unshielded']:.2f} of unshielded, "
            f"{r['batched_vs_camera_free']:.2f} of unshielded without the camera; target "
            f">= 0.33 of either; "
            f"x{r['batched_vs_shielded']:.2f} per-env)")
