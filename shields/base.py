"""``Shield``: the wrapper every shield shares; subclasses only say how candidate paths score.

A shield sits between a driver (teleoperator or policy) and the env. Each ``step(action)``
(= ``apply(assess(action))``):

1. builds the candidate twist sequences (rows, horizon, 2): early warning scores one row, the
   riskiest future; multi-path scores the proposed action held for ``horizon`` periods, the
   proposal slowed by each of ``slow_factors`` (same curvature) and the ``paths`` fixed paths
   LL, L, C, R, RR (all in one batch);
2. asks the subclass for traversable probabilities (rows, horizon + 1) (see ``decision``);
3. decides (``decision.decide_*``), steps the env with the executed action, subtracts the
   optional intervention penalty from the reward and adds ``info["shield"]``. Multi-path keeps a
   safe proposal, else drives the fastest slowed proposal that is safe over the stop window,
   else steers along a path or stops.

No fixed point: after ``hold_steps`` consecutive stops, multi-path drives the slowest slowed
proposal ("creep") whenever the real current frame alone finds its footprint safe (p(t) >=
``p_creep``), and early warning passes the proposal ("release") whenever the riskiest future's
p(t) >= p_min, else the proposal at the slowest of ``slow_factors`` ("creep", the second
early-warning row) whenever that row's p(t) >= ``p_creep``, for as long as it stays so (a
release or a creep does not end the hold; a step that passes on its own does): the predicted
frames can be wrong for good on an unchanged view (blurred, or a person who never walks in),
the real frame can not, so a shield never holds a robot still forever on a frame whose next
step it finds clear. Without the rule, early warning holds a careful driver for many seconds
beside a person its future maps keep walking into the path, or at a doorway whose floor seam or
door jamb the maps read as blocked within the riskiest future's first 0.27 m but not within a
creep's 0.15 m.
The creep's own threshold ``p_creep`` may be lower than ``p_min``: a creep drives 1/4 of the
proposal's speed for one period and is judged again the next (the floor shield's 0.5 frees the
validation doorways whose seams its maps read 0.57-0.62, under its p_min of 0.8).

Bounded holds: the creep still needs the real frame to read clear, and a stationary robot sees
the same frame, so a floor the net misreads right in front of the robot (p(t) 0.49 against a
p_creep of 0.5, with 2 m free ahead) would hold it for good. So after ``max_hold`` stops in a
row of a proposal that drives forward (9: 3 s), whatever the scores, the next period is a
*probe*: the proposal at the slowest of ``slow_factors`` (1/4: at most 4.2 cm at 0.125 m/s),
alarmed, then the rules judge again on the new frame. No forward proposal is then held for more
than ``max_hold`` periods in a row by any frame (fail-safe stops on a prediction failure
excepted). The probe is the price: a driver who pushes on in one direction into an obstacle the
shield stopped it before moves 4.2 cm per ``max_hold + 1`` periods; one who turns away, as a
driver held by an alarm does (the evaluation's reckless driver turns after two held periods),
never meets one, as the stop count restarts on every period that does not stop a forward
proposal.

Fail safe, for genuine prediction failures only: if scoring raises one of ``PREDICTION_ERRORS``
(a shield's own ``PredictionError`` for unusable model outputs, NumPy's FloatingPointError under
``np.errstate``, MemoryError) or returns NaN, inf, the wrong shape or values outside [0, 1], the
shield stops (see ``decision.stop_action``) and reports the reason in
``info["shield"]["failure"]``. Anything else propagates, RuntimeError included: torch raises it
for shape, dtype and device bugs, which a silent permanent stop would hide (torch's own CPU
allocation failures are RuntimeErrors too, indistinguishable from those bugs by type, and
propagate as well). Configuration is checked up front: the env's control period (``dt``, where
the env has one) against ``CONTROL_PERIOD``, since the nets, the horizon and every window count
periods of 1/3 s; the observation entries a shield reads (``Shield.observation_needs``) against
the observation space at construction and against the observation at every reset, with a
ValueError that names the entry and what to change; and a learned shield's predictor once on a
blank observation at construction (``Shield._check_predictor``), so that a net that does not fit
the frames raises a ValueError there. Reversing faster than ``max_reverse`` is stopped too: the
camera cannot see behind.

``info["shield"]`` (deterministic, no wall-clock times): ``mode``; ``proposed`` and ``executed``
(2,) float32 [v m/s, omega rad/s]; ``source`` ("proposed", "release", a slowed row, "creep",
"probe", a path name, or "stop"); ``intervened`` (executed != proposed), ``alarm``, ``stop`` (bool);
``failure`` ("" when none); ``rows`` (names of the scored candidates), ``twists`` (rows, 2) their
commands, ``probabilities`` (rows, horizon + 1) float32, always finite, and ``scored`` (rows,
horizon + 1) bool, True where ``probabilities`` holds a score: False (and the probability 0.0)
where a lazy shield did not need it (see "Lazy decisions") and everywhere after a failure.
``info["cost"]`` is 1.0 on a collision or fall (Safety-Gymnasium).

Lazy decisions (``lazy_paths``): a multi-path shield scores the rows in the order the rules read
them and stops as soon as the decision is known: the proposal; if it is unsafe, its slowed
versions one by one, fastest first, up to the first safe one; if none is, the paths (only for a
proposal that drives forward, ``decision.CREEP``). Early warning scores the riskiest future, and
the creep row only when the hold rule reads it. A row whose real-frame score p(t) alone
(``_current_probabilities``, where a shield has it cheaply) is below ``p_min`` is unsafe in
every window and is not rolled out, and a reversing proposal, stopped whatever the scores, is
not scored at all. The decision is the eager one: every rule reads unscored entries as unsafe,
exactly where the eager scores are unsafe or not read (the creep rule reads only p(t)).

Observations, action space and the env's random stream pass through untouched; a shield's own
randomness (if any) comes from ``self.rng``, seeded from ``seed`` and the reset seed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from vunet_gym.envs.constants import CONTROL_HZ, CONTROL_PERIOD, W_MAX
from vunet_gym.envs.world_env import check_action
from vunet_gym.shields import decision as dc

MODES = ("early_warning", "multipath")
SLOW_FACTORS = (0.5, 0.25)  # multi-path: the proposal at 1/2 and 1/4 speed are candidates too
HOLD_STEPS = 6  # multi-path: stops in a row (2 s) before the slowest slowed proposal may creep
MAX_HOLD = 9  # stops in a row of a forward proposal (3 s) after which the next period probes
HORIZON = 4  # predicted control periods per path, the paper's
MAX_REVERSE = 0.05  # m/s: the fastest reversing a shield passes (the camera looks ahead only)
STOP_STEPS = {"early_warning": 2, "multipath": 1}
"""Default stop windows. Early warning: the paper's p(t) .. p(t + 2). Multi-path: p(t), p(t + 1),
as a view is traversable when ~0.6 m ahead of it is free, the window then covers ~0.77 m at
0.5 m/s, close to the 0.67 m of the 4-period look-ahead; with p(t + 2) (~0.93 m), in a short
check with the reckless driver, even the oracle stopped or steered on 23 % of steps whose
proposal was collision-free for 4 periods (6 % with p(t + 1)), for the same collisions avoided.

Steer window (multi-path): a path replaces an unsafe proposal only if it is safe over the whole
horizon, p(t) .. p(t + horizon); otherwise the shield stops. On the validation buildings
(reckless driver, 10 episodes per scenario, p_min 0.5) this let 7 of 30 charges through against
11 of 30 with the stop window p(t), p(t + 1), at the same false stops (8.5-9.1 % against
8.3-9.9 % of steps): steering along a path that is clear for two periods but blocked after
them drove the robot into the next obstacle."""


class PredictionError(Exception):
    """A predictor's output is unusable (e.g. of the wrong shape): the shield stops."""


PREDICTION_ERRORS = (PredictionError, FloatingPointError, MemoryError)
"""Errors of a failed prediction, which the fail safe turns into a stop (module docstring); all
others propagate."""


class Entry(NamedTuple):
    """An observation entry a shield reads: its shape (None: any length along that axis) and
    dtype (a NumPy scalar type, or ``np.floating`` for any float)."""

    shape: tuple[int | None, ...]
    dtype: type[np.generic]

    def describe(self) -> str:
        """E.g. "of shape (128, 128, 3) uint8", "of shape (?, ?) float"."""
        dims = ", ".join("?" if n is None else str(n) for n in self.shape)
        dtype = "float" if self.dtype is np.floating else np.dtype(self.dtype).name
        return f"of shape ({dims}{',' if len(self.shape) == 1 else ''}) {dtype}"

    def fits(self, shape: tuple[int, ...], dtype: Any) -> bool:
        """Whether an array or Box of ``shape`` and ``dtype`` is this entry."""
        return (len(shape) == len(self.shape)
                and all(n is None or n == m for n, m in zip(self.shape, shape, strict=True))
                and np.issubdtype(dtype, self.dtype))


def check_observations(value: gym.spaces.Space | dict, needs: dict[str, Entry], who: str,
                       hint: str) -> None:
    """ValueError unless ``value``, an observation space (a Dict) or an observation (a dict),
    holds every entry of ``needs``; the message names ``who`` needs it and ``hint`` (what to
    change)."""
    if not needs:
        return
    space = isinstance(value, gym.spaces.Space)
    source = "observation space" if space else "observation at reset"
    items = value.spaces if isinstance(value, gym.spaces.Dict) else value
    if not isinstance(items, dict):
        raise ValueError(f"{who} needs Dict observations with {sorted(needs)}; the env's "
                         f"{source} is {value!r}. {hint}")
    for key, entry in needs.items():
        if key not in items:
            raise ValueError(f"{who} needs the observation {key!r} {entry.describe()}; the env's "
                             f"{source} has only {sorted(items)}. {hint}")
        item = items[key]
        shape, dtype = getattr(item, "shape", None), getattr(item, "dtype", None)
        if shape is None or dtype is None or not entry.fits(tuple(shape), dtype):
            got = (f"of shape {tuple(shape)} {np.dtype(dtype).name}"
                   if shape is not None and dtype is not None else f"a {type(item).__name__}")
            raise ValueError(f"{who} needs the observation {key!r} {entry.describe()}; the env's "
                             f"{source} gives one {got}. {hint}")


def check_control_period(env: gym.Env, who: str) -> None:
    """ValueError unless ``env``'s control period (``env.unwrapped.dt``, seconds, where it has
    one) is ``CONTROL_PERIOD``: ``who``'s nets, horizon and windows count periods of 1/3 s."""
    dt = getattr(env.unwrapped, "dt", None)
    if dt is not None and abs(float(dt) - CONTROL_PERIOD) > 1e-9:
        raise ValueError(f"{who} needs an env with a control period of 1/3 s (its nets, horizon "
                         f"and windows count periods of 1/3 s); this env's is {float(dt):.4g} s: "
                         f"make it with control_hz={CONTROL_HZ}")


def blank_observation(needs: dict[str, Entry]) -> dict[str, np.ndarray]:
    """Zeros of every entry of ``needs`` (a free axis of length 1, float as float32)."""
    return {key: np.zeros(tuple(1 if n is None else n for n in entry.shape),
                          np.float32 if entry.dtype is np.floating else entry.dtype)
            for key, entry in needs.items()}


def windows(mode: str, horizon: int = HORIZON, stop_steps: int | None = None,
            steer_steps: int | None = None) -> tuple[int, int]:
    """The effective (stop_steps, steer_steps) of a shield built with these arguments (None =
    the defaults); ValueError if a window does not fit in ``horizon``."""
    stop_steps = STOP_STEPS[mode] if stop_steps is None else stop_steps
    if horizon < 1 or not 0 <= stop_steps <= horizon:
        raise ValueError(f"need horizon >= 1 and 0 <= stop_steps <= horizon, got "
                         f"horizon={horizon}, stop_steps={stop_steps}")
    steer_steps = horizon if steer_steps is None else steer_steps
    if not 0 <= steer_steps <= horizon:
        raise ValueError(f"need 0 <= steer_steps <= horizon, got steer_steps={steer_steps}, "
                         f"horizon={horizon}")
    return stop_steps, steer_steps


class Shield(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base class of the shields: decision logic, fail safe, info and reward penalty.

    Args:
        env: a vunet_gym env (or a wrapper of one) with Dict observations ``image``,
            ``prev_image``, ``twist``, and a Box [v, omega] action.
        mode: "early_warning" (alarm / emergency stop on the riskiest future) or "multipath"
            (keep the proposed action, else steer along the safest path, else stop).
        p_min: traversable-probability threshold (the paper's 0.5).
        horizon: predicted control periods per path (the paper's 4, 1/3 s each).
        v_max: linear velocity of the virtual paths, m/s (the paper's 0.5).
        w0: angular step between multi-path paths, rad/s (the paper's 0.5).
        paths: number of multi-path paths, odd (the paper's 5).
        stop_steps: the stop window p(t) .. p(t + stop_steps); None = ``STOP_STEPS[mode]``.
        steer_steps: multi-path: the window p(t) .. p(t + steer_steps) a path must clear to
            replace an unsafe proposal; None = ``horizon`` (the whole predicted path).
        turn_on_stop: a stop keeps the proposed omega (True) or is a full stop (False).
        stop_turn: with ``turn_on_stop``, a stop turns on the spot at least this fast, rad/s, in
            the proposal's direction (``decision.stop_action``; 0 = the proposed omega as is).
        max_reverse: fastest reversing passed, m/s; the camera looks ahead only, so a proposal
            reversing faster is stopped (default 0.05: joypad noise around v = 0 passes).
        intervention_penalty: subtracted from the reward on every intervened step.
        slow_factors: multi-path: the proposal scaled by these (v and omega) are candidates too,
            tried fastest first before a path or a stop (() = none, the paper's rule); the
            slowest is also both modes' creep.
        hold_steps: stops in a row after which multi-path creeps on (the slowest slowed
            proposal; needs ``slow_factors``) and early warning releases the proposal, or creeps
            on, when the real frame finds the next period safe (module docstring; None = never).
        p_creep: the creep's threshold on its real-frame p(t), in [0, p_min] (module
            docstring); None = ``p_min``.
        max_hold: stops in a row of a forward proposal after which the next period is a probe,
            whatever the scores (module docstring, "Bounded holds"); None = never.
        seed: seed of the shield's own generator ``self.rng``.
        lazy_paths: score only the rows a decision needs, with the same decision (module
            docstring); None = the class's ``lazy_paths``, False = score every row every step.
    """

    lazy_paths = False
    """The default of the ``lazy_paths`` argument: score only the rows a decision needs (module
    docstring, "Lazy decisions"); on for the learned and privileged shields, whose rows cost
    much (a rollout, a look-ahead) against the cheap depth rows."""

    def __init__(self, env: gym.Env, mode: str = "multipath", p_min: float = 0.5,
                 horizon: int = HORIZON, v_max: float = 0.5, w0: float = 0.5, paths: int = 5,
                 stop_steps: int | None = None, steer_steps: int | None = None,
                 turn_on_stop: bool = True, stop_turn: float = 0.0,
                 max_reverse: float = MAX_REVERSE, intervention_penalty: float = 0.0,
                 slow_factors: tuple[float, ...] = SLOW_FACTORS,
                 hold_steps: int | None = HOLD_STEPS, p_creep: float | None = None,
                 max_hold: int | None = MAX_HOLD, seed: int = 0,
                 lazy_paths: bool | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(  # for env.spec; a subclass records first
            self, mode=mode, p_min=p_min, horizon=horizon, v_max=v_max, w0=w0, paths=paths,
            stop_steps=stop_steps, steer_steps=steer_steps, turn_on_stop=turn_on_stop,
            stop_turn=stop_turn, max_reverse=max_reverse, intervention_penalty=intervention_penalty,
            slow_factors=slow_factors, hold_steps=hold_steps, p_creep=p_creep,
            max_hold=max_hold, seed=seed, lazy_paths=lazy_paths)
        gym.Wrapper.__init__(self, env)
        check_control_period(env, type(self).__name__)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if not 0.0 <= p_min <= 1.0:
            raise ValueError(f"p_min must be in [0, 1], got {p_min}")
        stop_steps, steer_steps = windows(mode, horizon, stop_steps, steer_steps)
        if not w0 > 0.0:
            raise ValueError(f"w0 must be > 0 rad/s, got {w0}")
        if not 0.0 < v_max <= float(env.action_space.high[0]):
            raise ValueError(f"v_max must be in (0, {env.action_space.high[0]}] m/s, got {v_max}")
        self.mode, self.p_min, self.horizon, self.v_max = mode, p_min, horizon, v_max
        self.stop_steps, self.steer_steps = stop_steps, steer_steps
        if not 0.0 <= stop_turn <= W_MAX:
            raise ValueError(f"stop_turn must be in [0, {W_MAX}] rad/s, got {stop_turn}")
        self.turn_on_stop, self.stop_turn = turn_on_stop, stop_turn
        self.max_reverse = max_reverse
        self.intervention_penalty = intervention_penalty
        self.path_names = dc.path_names(paths)
        self.path_twists = dc.multipath_twists(paths, v_max, w0)
        if not all(0.0 < f < 1.0 for f in slow_factors):
            raise ValueError(f"slow_factors must be in (0, 1), got {slow_factors}")
        if hold_steps is not None and hold_steps < 1:
            raise ValueError(f"hold_steps must be >= 1 or None, got {hold_steps}")
        self.slow_factors = tuple(sorted(slow_factors, reverse=True)) if mode == "multipath" \
            else ()
        self.slow_names = dc.slow_names(self.slow_factors)
        self.creep_factor = min(slow_factors, default=None)  # the slowest slowed proposal
        self.hold_steps = hold_steps
        if p_creep is not None and not 0.0 <= p_creep <= p_min:
            raise ValueError(f"p_creep must be in [0, p_min] = [0, {p_min}], got {p_creep}")
        self.p_creep = p_min if p_creep is None else p_creep
        if max_hold is not None and max_hold < 1:
            raise ValueError(f"max_hold must be >= 1 or None, got {max_hold}")
        self.max_hold = max_hold
        self.probe_factor = self.creep_factor or min(SLOW_FACTORS)  # the creep, if any
        if lazy_paths is not None:
            self.lazy_paths = lazy_paths
        self._stops = 0  # consecutive stop verdicts applied
        self._pinned = 0  # of which in a row stopped a forward proposal (the probe's clock)
        self._seed = seed
        self.rng = np.random.default_rng(seed)
        self._obs: dict[str, np.ndarray] | None = None

    observation_hint = ""
    """What to change when the env's observations miss ``observation_needs`` (error messages)."""

    # ------------------------------------------------------------------ subclass hooks
    def observation_needs(self) -> dict[str, Entry]:
        """The observation entries the scores read (none here), checked against the observation
        space by the subclass's constructor and against the observation at every reset."""
        return {}

    def _check_observations(self, value: gym.spaces.Space | dict) -> None:
        check_observations(value, self.observation_needs(), type(self).__name__,
                           self.observation_hint)

    def _check_predictor(self, name: str) -> None:
        """Score one row on a blank observation (``blank_observation`` of
        ``observation_needs``): ValueError naming ``name`` (the predictor's argument) if that
        raises anything or gives unusable probabilities. A learned shield calls it at the end of
        its constructor, so that a net that does not fit the frames fails there, not as stops."""
        who = f"{type(self).__name__}'s {name}"
        needs = self.observation_needs()
        shapes = ", ".join(f"{k} {e.describe()}" for k, e in needs.items())
        twists = self.candidates(np.zeros(2, np.float32))[1][:1]
        try:
            _, why = self._score(blank_observation(needs), twists)
        except Exception as err:
            raise ValueError(f"{who} fails on a blank observation ({shapes}): "
                             f"{type(err).__name__}: {err}. Pass a {name} that takes these "
                             f"frames") from err
        if why:
            raise ValueError(f"{who} fails on a blank observation ({shapes}): {why}. Pass a "
                             f"{name} that takes these frames")

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        """Traversable probabilities (rows, H + 1) of the twist sequences ``twists``
        (rows, H, 2) [v m/s, omega rad/s] from the current observation."""
        raise NotImplementedError

    def _current_probabilities(self, obs: dict[str, np.ndarray],
                               twists: np.ndarray) -> np.ndarray | None:
        """p(t) (rows,) of the rows ``twists`` (rows, H, 2) from the real current frame alone,
        equal to column 0 of ``_probabilities``, for shields that have it cheaply (None here:
        a lazy decision then rolls out each row it reads)."""
        return None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.rng = np.random.default_rng([self._seed, seed])
        obs, info = self.env.reset(seed=seed, options=options)
        self._check_observations(obs)
        self._obs, self._stops, self._pinned = obs, 0, 0
        return obs, info

    def step(self, action):
        return self.apply(self.assess(action))

    def apply(self, verdict: dict[str, Any]):
        """Step the env with ``verdict["executed"]`` (a verdict from :meth:`assess` on the
        current observation): ``step`` is ``apply(assess(action))``, split so that a caller can
        look at the verdict before the world moves on."""
        obs, reward, terminated, truncated, info = self.env.step(verdict["executed"])
        reward = float(reward) - self.intervention_penalty * verdict["intervened"]
        info = dict(info)
        info.setdefault("cost", float(info.get("collision", False) or info.get("fall", False)))
        info["shield"] = verdict
        self._obs = obs
        keeps_hold = verdict["source"] in ("release", "creep", "probe")
        self._stops = self._stops + 1 if verdict["stop"] else self._stops if keeps_hold else 0
        pins = verdict["stop"] and verdict["proposed"][0] > dc.CREEP
        self._pinned = self._pinned + 1 if pins else 0
        return obs, reward, terminated, truncated, info

    def assess(self, action, obs: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
        """Decide on ``action`` (2,) [v m/s, omega rad/s] without stepping, from the last
        observation (or ``obs``, one of the env's): the ``info["shield"]`` dict (module
        docstring) that ``step`` would report. Privileged shields read the env's current state."""
        obs = self._obs if obs is None else obs
        if obs is None:
            raise RuntimeError("call reset() before step() or assess()")
        proposed = self._check_action(action)
        rows, twists = self.candidates(proposed)
        if self.lazy_paths:
            p, failure = self._score_lazily(obs, twists, proposed)
        else:
            p, failure = self._score(obs, twists)
        stopped = dc.stop_action(proposed, self.turn_on_stop, self.stop_turn)
        if failure or proposed[0] < -self.max_reverse:
            choice = dc.Decision(stopped, "stop", False, True)
        elif self.mode == "early_warning":
            choice = self._decide_early_warning(p, proposed, twists[1:, 0], stopped)
        else:
            choice = self._decide_multipath(p, proposed, twists[1:1 + len(self.slow_factors), 0],
                                            stopped)
        if choice.stop and not failure and self._probe_due(proposed):
            choice = dc.Decision((self.probe_factor * proposed).astype(np.float32), "probe",
                                 True, False)
        scored = np.isfinite(p) & (not failure)
        return {
            "mode": self.mode, "proposed": proposed, "executed": choice.executed,
            "source": choice.source, "intervened": not np.array_equal(choice.executed, proposed),
            "alarm": choice.alarm, "stop": choice.stop, "failure": failure, "rows": rows,
            "twists": twists[:, 0].astype(np.float32),
            "probabilities": np.where(scored, p, 0.0).astype(np.float32), "scored": scored,
        }

    # ------------------------------------------------------------------ helpers
    def _decide_early_warning(self, p: np.ndarray, proposed: np.ndarray, creep: np.ndarray,
                              stopped: np.ndarray) -> dc.Decision:
        """The riskiest future's (row 0 of ``p``) stop (``stopped``) or alarm; a stop after
        ``hold_steps`` stops releases the proposal, else creeps on (row 1, its twist ``creep``
        (1, 2), or (0, 2) without a creep row), if the real frame allows (module docstring)."""
        choice = dc.decide_early_warning(p[:1], proposed, self.p_min, self.stop_steps, stopped)
        if self._moves_on(choice, proposed, p[:1], self.p_min):
            return dc.Decision(np.asarray(proposed, np.float32), "release", choice.alarm, False)
        if len(creep) and self._moves_on(choice, proposed, p[1:], self.p_creep):
            return dc.Decision(creep[0].astype(np.float32), "creep", choice.alarm, False)
        return choice

    def _decide_multipath(self, p: np.ndarray, proposed: np.ndarray, slow: np.ndarray,
                          stopped: np.ndarray) -> dc.Decision:
        """Proposal, else the fastest safe slowed proposal (``slow`` (n, 2) their twists), else
        a path or a stop (``stopped``); a stop after ``hold_steps`` stops creeps on if the real
        frame allows (module docstring)."""
        n = len(self.slow_factors)
        p_slow = p[1:1 + n]
        choice = dc.decide_multipath(p[0], p[1 + n:], self.path_twists, self.path_names,
                                     proposed, self.p_min, self.stop_steps, self.steer_steps,
                                     stopped)
        if choice.source == "proposed" or n == 0:
            return choice
        i = dc.first_safe(p_slow, self.p_min, self.stop_steps)
        if i is not None:
            return dc.Decision(slow[i].astype(np.float32), self.slow_names[i], choice.alarm, False)
        if self._moves_on(choice, proposed, p_slow[-1:], self.p_creep):
            return dc.Decision(slow[-1].astype(np.float32), "creep", choice.alarm, False)
        return choice

    def _moves_on(self, choice: dc.Decision, proposed: np.ndarray, row: np.ndarray,
                  threshold: float) -> bool:
        """The no-fixed-point rule (module docstring): ``choice`` stops a proposal that drives
        forward, the robot has been held ``hold_steps`` stops in a row (``_hold_applies``), and
        the real frame finds ``row`` (1, H + 1), what would move on instead, safe: p(t) >=
        ``threshold``."""
        return (choice.stop and self._hold_applies(proposed)
                and dc.first_safe(row, threshold, 0) == 0)

    def _probe_due(self, proposed: np.ndarray) -> bool:
        """The hold bound (module docstring): ``proposed`` drives forward and ``max_hold``
        periods in a row have stopped it."""
        return (self.max_hold is not None and proposed[0] > dc.CREEP
                and self._pinned >= self.max_hold)

    def _held(self) -> bool:
        """The robot has been stopped ``hold_steps`` times in a row (releases and creeps
        included)."""
        return self.hold_steps is not None and self._stops >= self.hold_steps

    def _hold_applies(self, proposed: np.ndarray) -> bool:
        """The hold rule applies: the robot is ``_held`` and ``proposed`` drives forward
        (``decision.CREEP``)."""
        return self._held() and proposed[0] > dc.CREEP

    def candidates(self, proposed: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """Names and twist sequences (rows, H, 2) scored for the ``proposed`` action (2,)."""
        if self.mode == "early_warning":
            rows, first = ("riskiest",), dc.riskiest_twist(proposed, self.v_max)[None]
            if self.creep_factor is not None:
                rows, first = (*rows, "creep"), np.stack(
                    [first[0], self.creep_factor * np.asarray(proposed, np.float64)])
        else:
            rows = ("proposed", *self.slow_names, *self.path_names)
            mine = np.asarray(proposed, np.float64)
            slow = np.array(self.slow_factors, np.float64).reshape(-1, 1) * mine
            first = np.concatenate([mine[None], slow, self.path_twists])
        return rows, np.repeat(first[:, None, :], self.horizon, axis=1)

    def _score_lazily(self, obs: dict[str, np.ndarray], twists: np.ndarray,
                      proposed: np.ndarray) -> tuple[np.ndarray, str]:
        """Scores (rows, H + 1) of only the rows the decision reads (module docstring, "Lazy
        decisions"), NaN elsewhere, and the failure ("" if none; all NaN after one)."""
        p = np.full((len(twists), self.horizon + 1), np.nan, np.float32)
        if proposed[0] < -self.max_reverse:
            return p, ""
        now, failure = self._checked(lambda: self._current_probabilities(obs, twists),
                                     (len(twists),))
        if failure:
            return p, failure
        if now is not None:
            p[:, 0] = now
        if self.mode != "multipath":  # the riskiest future; the creep row's p(t) for a hold
            p[:1], failure = self._score(obs, twists[:1])
            if (not failure and now is None and len(twists) > 1
                    and self._hold_applies(proposed) and dc.below(p[0, 0], self.p_min)):
                p[1:], failure = self._score(obs, twists[1:])
            return (np.full_like(p, np.nan), failure) if failure else (p, "")

        def fill(rows: list[int]) -> str:
            """Score the ``rows`` that p(t) does not already find unsafe."""
            rows = [r for r in rows if now is None or not dc.below(now[r], self.p_min)]
            if not rows:
                return ""
            p[rows], why = self._score(obs, twists[rows])
            return why

        slowed = 1 + len(self.slow_factors)
        for i in range(slowed):  # the proposal, then its slowed versions, fastest first
            failure = fill([i])
            if failure or not dc.unsafe(p[i:i + 1], self.p_min, self.stop_steps)[0]:
                break
        else:
            if proposed[0] > dc.CREEP:  # else no path can replace it (decide_multipath)
                failure = fill(list(range(slowed, len(twists))))
        return (np.full_like(p, np.nan), failure) if failure else (p, "")

    def _score(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> tuple[np.ndarray, str]:
        """Scores (rows, H + 1) of ``twists`` and "" or why they are unusable (then a stop)."""
        return self._checked(lambda: self._probabilities(obs, twists),
                             (len(twists), self.horizon + 1))

    @staticmethod
    def _checked(compute: Callable[[], np.ndarray | None],
                 shape: tuple[int, ...]) -> tuple[np.ndarray | None, str]:
        """``compute()`` as float32 of ``shape`` and "", or (all NaN, why) if it failed (the fail
        safe, module docstring) or gave NaN, inf, values outside [0, 1] or the wrong shape;
        (None, "") if it gave None."""
        try:
            p = compute()
        except PREDICTION_ERRORS as e:  # fail safe (module docstring)
            return np.full(shape, np.nan, np.float32), f"{type(e).__name__}: {e}"
        if p is None:
            return None, ""
        p = np.asarray(p, np.float32)
        if p.shape != shape:
            return (np.full(shape, np.nan, np.float32),
                    f"probabilities of shape {p.shape}, expected {shape}")
        if not np.all(np.isfinite(p)):
            return p, "NaN or inf probability"
        if p.min() < 0.0 or p.max() > 1.0:
            return p, f"probability outside [0, 1] ({p.min():.3g} .. {p.max():.3g})"
        return p, ""

    def _check_action(self, action) -> np.ndarray:
        return check_action(np.asarray(action, np.float32), self.env.action_space).astype(
            np.float32)
