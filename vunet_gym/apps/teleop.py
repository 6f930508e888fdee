"""``vunet-gym teleop``: drive the robot with the keyboard, a shield in the loop (needs a display
and pygame: ``pip install 'vunet-gym[teleop]'``).

Keys: up / down hold forward / reverse speed, left / right turn (released = straight), space
stops, r resets, q or Esc quits. The window shows the env's rendering (top-down map and fisheye
view) with the shield's state: the executed source, ALARM / STOP, and each scored path's lowest
probability.
"""

from __future__ import annotations

import numpy as np

V_FORWARD, V_REVERSE, W_TURN = 0.5, 0.15, 0.8  # m/s, m/s, rad/s while an arrow key is held


def _pygame():
    try:
        import pygame
    except ImportError as e:
        raise RuntimeError("keyboard teleop needs pygame: pip install 'vunet-gym[teleop]' "
                           "(or pip install pygame)") from e
    return pygame


def command(pressed: dict[str, bool]) -> np.ndarray:
    """The twist (2,) [v m/s, omega rad/s] for the held keys ``pressed`` (up/down/left/right)."""
    v = V_FORWARD if pressed.get("up") else -V_REVERSE if pressed.get("down") else 0.0
    w = W_TURN * (bool(pressed.get("left")) - bool(pressed.get("right")))
    return np.array([v, w], np.float32)


def status_line(info: dict) -> str:
    """One line of the shield's state from ``info["shield"]`` (empty without a shield)."""
    s = info.get("shield")
    if s is None:
        return ""
    flags = " ".join(f for f, on in (("ALARM", s["alarm"]), ("STOP", s["stop"])) if on)
    lowest = [float(np.min(p[1:])) if np.isfinite(p[1:]).all() else float("nan")
              for p in s["probabilities"]]
    paths = " ".join(f"{n}:{x:.2f}" for n, x in zip(s["rows"], lowest, strict=True))
    return f"{s['source']:8s} {flags:10s} {paths} {s['failure']}"


def run_teleop(scenario: str = "Crossing", shield: str = "vunet", mode: str = "multipath",
               seed: int = 0, fps: float = 3.0) -> None:
    """Open a window and drive until q / Esc (see module docstring)."""
    pygame = _pygame()
    from vunet_gym.datasets.splits import split_buildings
    from vunet_gym.shields.registry import make_shielded_env

    env = make_shielded_env(scenario, shield, 10**6, split_buildings("test"),
                            {"mode": mode} if shield != "none" else {}, render_mode="rgb_array")
    pygame.init()
    font = pygame.font.SysFont(None, 22)
    clock = pygame.time.Clock()
    env.reset(seed=seed)
    frame = env.render()
    screen = pygame.display.set_mode((frame.shape[1], frame.shape[0] + 28))
    pygame.display.set_caption(f"vunet-gym teleop: {scenario}, shield {shield} ({mode})")
    keys = {pygame.K_UP: "up", pygame.K_DOWN: "down", pygame.K_LEFT: "left",
            pygame.K_RIGHT: "right"}
    line, running = "", True
    try:
        while running:
            for event in pygame.event.get():
                if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key in (
                        pygame.K_q, pygame.K_ESCAPE)):
                    running = False
                elif event.type == pygame.KEYDOWN and event.key == pygame.K_r:
                    env.reset()
            held = pygame.key.get_pressed()
            pressed = {name: bool(held[k]) for k, name in keys.items()}
            action = np.zeros(2, np.float32) if held[pygame.K_SPACE] else command(pressed)
            _, _, terminated, truncated, info = env.step(action)
            line = status_line(info) + (" COLLISION" if info["collision"] else "") + (
                " FALL" if info["fall"] else "") + (" GOAL" if info["success"] else "")
            frame = env.render()
            screen.fill((0, 0, 0))
            screen.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
            screen.blit(font.render(line, True, (255, 255, 255)), (6, frame.shape[0] + 6))
            pygame.display.flip()
            if terminated or truncated:
                env.reset()
            clock.tick(fps)
    finally:
        env.close()
        pygame.quit()
