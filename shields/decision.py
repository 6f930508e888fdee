"""The shields' decision rules (the paper's assisted-teleoperation applications), in NumPy.

Every shield scores candidate twist sequences with traversable probabilities ``p`` of shape
(rows, horizon + 1): column 0 is p(t), the current view (the same for every row), column k is
p(t + k), the view after holding the row's twist for k control periods. These functions turn
the scores into the executed action; they know nothing about how the scores were made.

Windows: a path is *unsafe* if one of p(t) .. p(t + stop_steps) is below ``p_min`` and *warns*
if one of p(t + stop_steps + 1) .. p(t + horizon) is; NaN and inf count as below (fail safe).
Early warning uses the paper's ``stop_steps`` = 2 (stop on p(t), p(t + 1), p(t + 2); alarm on
p(t + 3), p(t + 4)). Multi-path steers into a path only if it is safe over p(t) ..
p(t + steer_steps) (shields.base.windows).

Stopping sets the linear velocity to 0 (``stop_action``; the rules take the stop twist as
``stopped``). With ``turn_on_stop`` (default) the proposed angular velocity is kept: the robot's
disc turning about its own centre sweeps no new floor, and a driver (or a policy) stopped facing
a wall can still turn away; ``stop_turn`` > 0 makes a stop turn at least that fast, in the
proposal's direction (left when it goes straight), so a policy that keeps pushing ahead at what
it is stopped before turns away from it instead of standing there. ``turn_on_stop=False`` is the
paper's full emergency stop, [0, 0].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vunet_gym.envs.constants import W_MAX

CREEP = 0.05  # m/s: multi-path never steers a proposal this slow (or reversing) into a path


def path_names(paths: int) -> tuple[str, ...]:
    """Names of ``paths`` (odd) multi-path candidates, left to right: LL, L, C, R, RR for 5."""
    if paths < 1 or paths % 2 == 0:
        raise ValueError(f"paths must be a positive odd number, got {paths}")
    half = paths // 2
    return tuple("L" * (half - i) if i < half else "R" * (i - half) if i > half else "C"
                 for i in range(paths))


def multipath_twists(paths: int, v_max: float, w0: float) -> np.ndarray:
    """(paths, 2) [v m/s, omega rad/s]: v_max and omega in {.., 2 w0, w0, 0, -w0, -2 w0, ..}."""
    half = paths // 2
    omegas = w0 * np.arange(half, -half - 1, -1, dtype=np.float64)
    if np.abs(omegas).max() > W_MAX + 1e-9:
        raise ValueError(f"paths={paths} and w0={w0} give |omega| = {np.abs(omegas).max():.2f} "
                         f"rad/s, above the robot's limit {W_MAX}")
    path_names(paths)
    return np.stack([np.full(paths, v_max), omegas], axis=1)


def riskiest_twist(proposed: np.ndarray, v_max: float, eps: float = 1e-3) -> np.ndarray:
    """The early-warning virtual twist (2,) [v_max, v_max / r_c] from the proposed [v_c, omega_c].

    r_c = v_c / omega_c is the teleoperator's turning radius, signed like omega (> 0 = turning
    left). Following the authors' node (original-code.md 3.1): straight if |omega_c| < eps or when
    reversing (v_c < 0); the tightest turn (+-1 rad/s) when turning on the spot (|v_c| < eps);
    else omega = v_max / r_c = v_max * omega_c / v_c, clipped to +-1 rad/s. (The node scales its
    joystick's v by 2.5 first; here commands are already in m/s.)
    """
    v, w = float(proposed[0]), float(proposed[1])
    if abs(w) < eps or v <= -eps:
        omega = 0.0
    elif abs(v) < eps:
        omega = float(np.sign(w)) * W_MAX
    else:
        omega = float(np.clip(v_max * w / v, -W_MAX, W_MAX))
    return np.array([v_max, omega])


@dataclass(frozen=True)
class Decision:
    """The executed action (2,) float32, which candidate it came from ("proposed", a path name or
    "stop"), and the alarm and stop flags."""

    executed: np.ndarray
    source: str
    alarm: bool
    stop: bool


def stop_action(proposed: np.ndarray, turn_on_stop: bool, stop_turn: float = 0.0) -> np.ndarray:
    """(2,) float32: [0, omega_proposed] with ``turn_on_stop``, its |omega| raised to at least
    ``stop_turn`` rad/s (the sign of omega_proposed, + when |omega_proposed| < 1e-3; at most
    W_MAX), else [0, 0]."""
    w = float(proposed[1]) if turn_on_stop else 0.0
    if turn_on_stop and abs(w) < stop_turn:
        w = min(stop_turn, W_MAX) * (-1.0 if w <= -1e-3 else 1.0)
    return np.array([0.0, w], np.float32)


def below(p: np.ndarray, p_min: float) -> np.ndarray:
    """Elementwise: ``p`` below ``p_min``, or not finite (NaN, inf: no probability, fail safe)."""
    return ~(np.isfinite(p) & (p >= p_min))


def unsafe(p: np.ndarray, p_min: float, stop_steps: int) -> np.ndarray:
    """(rows,) bool: some p(t) .. p(t + stop_steps) ``below`` ``p_min``; ``p`` is (rows, H + 1)."""
    return np.any(below(p[:, : stop_steps + 1], p_min), axis=1)


def warns(p: np.ndarray, p_min: float, stop_steps: int) -> np.ndarray:
    """(rows,) bool: some p(t + stop_steps + 1) .. p(t + H) ``below`` ``p_min``."""
    return np.any(below(p[:, stop_steps + 1:], p_min), axis=1)


def decide_early_warning(p: np.ndarray, proposed: np.ndarray, p_min: float, stop_steps: int,
                         stopped: np.ndarray) -> Decision:
    """Early obstacle detection: ``p`` (1, H + 1) scores the riskiest future. Emergency stop
    (the twist ``stopped``) if it is unsafe, alarm if it warns, else the proposed action
    passes."""
    stop = bool(unsafe(p, p_min, stop_steps)[0])
    alarm = bool(warns(p, p_min, stop_steps)[0])
    if stop:
        return Decision(stopped, "stop", alarm, True)
    return Decision(np.asarray(proposed, np.float32), "proposed", alarm, False)


def slow_names(factors: tuple[float, ...]) -> tuple[str, ...]:
    """Row names of the proposal slowed by ``factors``: "slow 1/2", "slow 1/4", .."""
    return tuple(f"slow 1/{round(1 / f)}" if abs(1 / f - round(1 / f)) < 1e-9 else f"slow x{f:g}"
                 for f in factors)


def first_safe(p: np.ndarray, p_min: float, window: int) -> int | None:
    """Index of the first row of ``p`` (rows, H + 1) safe over p(t) .. p(t + ``window``), or
    None."""
    safe = np.flatnonzero(~unsafe(p, p_min, window))
    return int(safe[0]) if len(safe) else None


def decide_multipath(p_proposed: np.ndarray, p_paths: np.ndarray, twists: np.ndarray,
                     names: tuple[str, ...], proposed: np.ndarray, p_min: float, stop_steps: int,
                     steer_steps: int, stopped: np.ndarray) -> Decision:
    """Multi-path steering.

    ``p_proposed`` (H + 1,) scores the proposed action held for H periods, ``p_paths`` (P, H + 1)
    the paths with commands ``twists`` (P, 2). Keep the proposed action if it is safe; else take,
    among the paths safe over p(t) .. p(t + ``steer_steps``), the one with the highest minimum
    probability over the predicted steps (ties: the one whose omega is closest to the proposed
    omega); else stop (the twist ``stopped``). A proposal that does not drive forward (v <=
    ``CREEP``: standing, turning on the spot) is only ever stopped, never replaced by a path at
    v_max: in closed loop, steering a driver's turn on the spot into a path drove the
    robot into the obstacle it was turning away from. Alarm when the proposed action is unsafe or
    warns.
    """
    mine = np.asarray(p_proposed)[None]
    alarm = bool(unsafe(mine, p_min, stop_steps)[0] or warns(mine, p_min, stop_steps)[0])
    if not unsafe(mine, p_min, stop_steps)[0]:
        return Decision(np.asarray(proposed, np.float32), "proposed", alarm, False)
    safe = ~unsafe(p_paths, p_min, steer_steps) & (proposed[0] > CREEP)
    if not safe.any():
        return Decision(stopped, "stop", alarm, True)
    worst = np.where(safe, p_paths[:, 1:].min(axis=1), -np.inf)
    deviation = np.abs(twists[:, 1] - proposed[1])
    best = int(np.lexsort((deviation, -worst))[0])
    return Decision(twists[best].astype(np.float32), names[best], alarm, False)
