"""``vunet-gym teleop``: drive the robot with the keyboard, a shield in the loop (needs a display
and pygame: ``pip install 'vunet-gym[teleop]'``).

Keys: up / down hold forward / reverse speed, left / right turn (released = straight), space
stops, r resets, q or Esc quits. Reverse is 0.05 m/s, the fastest any shield passes (the camera
looks ahead only; ``shields.base.MAX_REVERSE``). The window shows the env's rendering (top-down
map and fisheye view) with the shield's state: the executed source, ALARM / STOP, and each
scored candidate's lowest probability.

Everything but the window (:func:`command`, :func:`make_teleop_env`, :func:`drive`) runs
without pygame.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from vunet_gym.shields.base import MAX_REVERSE

V_FORWARD, V_REVERSE, W_TURN = 0.5, MAX_REVERSE, 0.8  # m/s, m/s, rad/s while a key is held
DEFAULT_SHIELD = "floor"  # the default shield, at its own p_min (shields.registry.default_p_min)


def _pygame():
    try:
        import pygame
    except ImportError as e:
        raise RuntimeError("keyboard teleop needs pygame: pip install 'vunet-gym[teleop]' "
                           "(or pip install pygame)") from e
    return pygame


def command(pressed: dict[str, bool]) -> np.ndarray:
    """The twist (2,) float32 [v m/s, omega rad/s] for the held keys ``pressed`` (names "up",
    "down", "left", "right", "stop"; absent = not held): "stop" wins, opposite keys cancel."""
    if pressed.get("stop"):
        return np.zeros(2, np.float32)
    v = V_FORWARD * bool(pressed.get("up")) - V_REVERSE * bool(pressed.get("down"))
    w = W_TURN * (bool(pressed.get("left")) - bool(pressed.get("right")))
    return np.array([v, w], np.float32)


def status_line(info: dict) -> str:
    """One line of the shield's state from ``info["shield"]`` (empty without a shield): the
    executed source, ALARM / STOP, each fully scored candidate's lowest future probability."""
    s = info.get("shield")
    if s is None:
        return ""
    flags = " ".join(f for f, on in (("ALARM", s["alarm"]), ("STOP", s["stop"])) if on)
    paths = " ".join(f"{name}:{float(p[1:].min()):.2f}"
                     for name, p, scored in zip(s["rows"], s["probabilities"], s["scored"],
                                                strict=True) if scored.all())
    return f"{s['source']:8s} {flags:10s} {paths} {s['failure']}"


def make_teleop_env(scenario: str = "Crossing", shield: str = DEFAULT_SHIELD,
                    mode: str = "multipath") -> gym.Env:
    """The ``scenario`` env on the held-out test buildings, rendering ``rgb_array``, no step
    limit, wrapped in ``shield`` ("none": unshielded) in ``mode`` at the shield's own p_min."""
    from vunet_gym.datasets.splits import split_buildings
    from vunet_gym.shields.registry import make_shielded_env

    return make_shielded_env(scenario, shield, 10**6, split_buildings("test"),
                             {"mode": mode} if shield != "none" else {}, render_mode="rgb_array")


def drive(env: gym.Env, action: np.ndarray) -> tuple[dict[str, Any], str, bool]:
    """One period of ``action`` (2,) [v m/s, omega rad/s]: the step's info, the status line
    (:func:`status_line` and COLLISION / FALL / GOAL) and whether the episode ended."""
    _, _, terminated, truncated, info = env.step(action)
    events = " ".join(name for name, key in (("COLLISION", "collision"), ("FALL", "fall"),
                                             ("GOAL", "success")) if info.get(key))
    return info, f"{status_line(info)} {events}".strip(), bool(terminated or truncated)


def run_teleop(scenario: str = "Crossing", shield: str = DEFAULT_SHIELD, mode: str = "multipath",
               seed: int = 0, fps: float = 3.0) -> None:
    """Open a window and drive until q / Esc (see module docstring)."""
    pygame = _pygame()
    env = make_teleop_env(scenario, shield, mode)
    pygame.init()
    font = pygame.font.SysFont(None, 22)
    clock = pygame.time.Clock()
    env.reset(seed=seed)
    frame = env.render()
    screen = pygame.display.set_mode((frame.shape[1], frame.shape[0] + 28))
    pygame.display.set_caption(f"vunet-gym teleop: {scenario}, shield {shield} ({mode})")
    keys = {pygame.K_UP: "up", pygame.K_DOWN: "down", pygame.K_LEFT: "left",
            pygame.K_RIGHT: "right", pygame.K_SPACE: "stop"}
    running = True
    try:
        while running:
            for event in pygame.event.get():
                if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key in (
                        pygame.K_q, pygame.K_ESCAPE)):
                    running = False
                elif event.type == pygame.KEYDOWN and event.key == pygame.K_r:
                    env.reset()
            held = pygame.key.get_pressed()
            _, line, done = drive(env, command({name: bool(held[k]) for k, name in keys.items()}))
            frame = env.render()
            screen.fill((0, 0, 0))
            screen.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
            screen.blit(font.render(line, True, (255, 255, 255)), (6, frame.shape[0] + 6))
            pygame.display.flip()
            if done:
                env.reset()
            clock.tick(fps)
    finally:
        env.close()
        pygame.quit()
