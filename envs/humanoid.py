"""An animated walking person for the pybullet world: pybullet_data's DeepMimic humanoid.

The humanoid (``humanoid/humanoid.urdf``, y-up in its file, forward = +x, its right = +z) is
loaded rotated +90 degrees about x so that it stands z-up, facing +x with its right towards -y,
then yawed to the requested heading. Its body joints play the DeepMimic walk cycle
(``data/motions/humanoid3d_walk.txt``: 39 frames at 30 Hz, one cycle = two steps, 1.24 m of
root travel at the file's native scale 0.25). The motion's root translation is ignored; for each
phase the root height is set so that the lowest point of the body touches the floor (z = 0), which
is exact for a walk (one foot is always on the ground).

Pose table: the cycle is resampled once per process to ``TABLE_SIZE`` (256) phases (slerp for the
spherical joints and the root, linear for the knees and elbows); :meth:`Humanoid.set_pose` picks
the nearest sample (<= 0.2 % of a cycle, under 3 mm of walking), so posing is two pybullet calls
(``resetBasePositionAndOrientation`` + a batched ``resetJointStatesMultiDof``), about 0.03 ms.

People are kinematic: every link has collision group and mask 0 (nothing collides with them,
neither the robot nor the building nor a falling box) and the multibody is put to sleep with
wake-up disabled, so ``stepSimulation`` does not integrate it at all (an awake fixed-base humanoid
costs ~0.4 ms per 240 Hz physics step and its free spherical joints flop under gravity). Contact
between the robot and a person is therefore *not* a physics contact: the environment detects it
geometrically, treating each person as a disc of radius ``PERSON_RADIUS`` (0.25 m) around the
crowd model's position (``crowd.py``).

Colour: one rgba per body part (``PARTS``: shirt, forearms, pants, skin, shoes), set per link
with ``changeVisualShape``; :func:`random_outfit` draws a readable outfit from a caller's rng.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

from vunet_gym.files import atomic_open, cache_dir

from .crowd import PERSON_RADIUS

__all__ = ["PERSON_RADIUS", "PARTS", "TABLE_SIZE", "Humanoid", "random_outfit"]

TABLE_SIZE = 256
"""Number of resampled phases of the walk cycle."""
PARTS = ("shirt", "forearms", "pants", "skin", "shoes")
"""Body parts that take a colour."""

_URDF = "humanoid/humanoid.urdf"
_MOTION = "data/motions/humanoid3d_walk.txt"
_NATIVE_SCALE = 0.25  # the scale the DeepMimic motion data is recorded at (metres)
# Joint order in a DeepMimic humanoid motion frame (after duration, root pos(3), root quat(4)).
_MOTION_JOINTS = (
    "chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
    "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow",
)
_REVOLUTE = {"right_knee", "right_elbow", "left_knee", "left_elbow"}
_LINK_PART = {
    "root": "pants", "chest": "shirt", "neck": "skin",
    "right_shoulder": "shirt", "left_shoulder": "shirt",
    "right_elbow": "forearms", "left_elbow": "forearms",
    "right_wrist": "skin", "left_wrist": "skin",
    "right_hip": "pants", "left_hip": "pants", "right_knee": "pants", "left_knee": "pants",
    "right_ankle": "shoes", "left_ankle": "shoes",
}
_DEFAULT_OUTFIT = {
    "shirt": (0.15, 0.35, 0.75, 1.0), "forearms": (0.15, 0.35, 0.75, 1.0),
    "pants": (0.12, 0.12, 0.16, 1.0), "skin": (0.80, 0.62, 0.50, 1.0),
    "shoes": (0.08, 0.08, 0.08, 1.0),
}
_Q_UP = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # +90 deg about x: y-up -> z-up
_SLEEP = p.ACTIVATION_STATE_ENABLE_SLEEPING | p.ACTIVATION_STATE_SLEEP
_SLEEP |= p.ACTIVATION_STATE_DISABLE_WAKEUP


def random_outfit(rng: np.random.Generator) -> dict[str, tuple[float, float, float, float]]:
    """A random, readable outfit: rgba in [0, 1] per part of ``PARTS``, drawn only from ``rng``.

    Shirts get a random hue with enough saturation and brightness to stand out from walls in a
    128-px fisheye; pants, shoes and skin come from small realistic palettes with jitter.
    """
    h, s, v = rng.uniform(0.0, 1.0), rng.uniform(0.45, 0.9), rng.uniform(0.5, 0.95)
    shirt = _hsv_to_rgb(h, s, v)
    pants = [(0.16, 0.24, 0.45), (0.10, 0.10, 0.12), (0.35, 0.35, 0.38), (0.62, 0.55, 0.40),
             (0.35, 0.24, 0.16), (0.10, 0.13, 0.28), (0.25, 0.32, 0.22)]
    skin = [(0.95, 0.80, 0.68), (0.87, 0.69, 0.55), (0.76, 0.57, 0.42), (0.62, 0.44, 0.30),
            (0.45, 0.31, 0.21), (0.32, 0.22, 0.15)]
    shoes = [(0.06, 0.06, 0.06), (0.85, 0.85, 0.85), (0.30, 0.20, 0.12), (0.20, 0.20, 0.25)]

    def pick(palette, jitter):
        c = np.asarray(palette[int(rng.integers(len(palette)))]) + rng.uniform(-jitter, jitter, 3)
        return tuple(float(x) for x in np.clip(c, 0.0, 1.0)) + (1.0,)

    out = {"shirt": shirt + (1.0,), "pants": pick(pants, 0.04), "skin": pick(skin, 0.03),
           "shoes": pick(shoes, 0.03)}
    out["forearms"] = out["shirt"] if rng.uniform() < 0.5 else out["skin"]  # long/short sleeves
    return out


def _hsv_to_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    i = int(h * 6.0) % 6
    f = h * 6.0 - math.floor(h * 6.0)
    a, b, c = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return [(v, c, a), (b, v, a), (a, v, c), (a, b, v), (c, a, v), (v, a, b)][i]


def _urdf_path() -> str:
    """pybullet_data's humanoid URDF with an ``<axis>`` on each spherical joint.

    The axis is meaningless for a spherical joint, but without it pybullet prints eight
    "no axis element" warnings per humanoid loaded. The copy lives in the per-user cache
    (:func:`vunet_gym.files.cache_dir`); a cached file is used only if its text is exactly the
    patched text, otherwise it is rewritten atomically. Raises OSError if it cannot be written.
    """
    src = Path(pybullet_data.getDataPath()) / _URDF
    text = src.read_text(encoding="latin-1")
    patched = re.sub(r'(<joint name="[^"]*" type="spherical"\s*>)', r'\1<axis xyz="0 0 1"/>',
                     text)
    digest = hashlib.sha1(patched.encode("latin-1")).hexdigest()[:12]
    dst = cache_dir() / f"humanoid_{digest}.urdf"
    if dst.is_file() and dst.read_bytes() == patched.encode("latin-1"):
        return str(dst)
    with atomic_open(dst, "wb") as f:
        f.write(patched.encode("latin-1"))
    return str(dst)


def _slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Slerp between unit quaternions q0, q1 (..., 4) at fractions t (...)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-6
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, sin))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, sin))
    q = w0[..., None] * q0 + w1[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass(frozen=True)
class _Cycle:
    urdf: str
    joint_targets: tuple  # per phase sample: list of per-joint target lists (pybullet order)
    root_quat: tuple  # per phase sample: (x, y, z, w) of q_up * q_root, z-up world
    root_z: np.ndarray  # (TABLE_SIZE,) base height (m, native scale) putting the body on z = 0
    height: float  # m, native scale: tallest AABB height over the cycle
    stride: float  # m, native scale: root travel per cycle


@functools.cache
def _walk_cycle() -> _Cycle:
    """Parse, resample and calibrate the walk cycle once per process (private DIRECT client)."""
    data = json.loads((Path(pybullet_data.getDataPath()) / _MOTION).read_text())
    frames = np.asarray(data["Frames"], dtype=np.float64)
    dur = frames[:-1, 0]
    times = np.concatenate([[0.0], np.cumsum(dur)])
    period = times[-1]
    stride = float(frames[-1, 1] - frames[0, 1])
    t = np.arange(TABLE_SIZE) / TABLE_SIZE * period
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(frames) - 2)
    frac = (t - times[k]) / np.maximum(dur[k], 1e-9)

    def wxyz_to_xyzw(q):
        return q[..., [1, 2, 3, 0]]

    root = _slerp(wxyz_to_xyzw(frames[k, 4:8]), wxyz_to_xyzw(frames[k + 1, 4:8]), frac)
    cols, c = {}, 8
    for name in _MOTION_JOINTS:
        n = 1 if name in _REVOLUTE else 4
        cols[name] = slice(c, c + n)
        c += n
    assert c == frames.shape[1], "unexpected DeepMimic motion layout"
    per_joint = {}
    for name in _MOTION_JOINTS:
        a, b = frames[k, cols[name]], frames[k + 1, cols[name]]
        if name in _REVOLUTE:
            per_joint[name] = a + frac[:, None] * (b - a)
        else:
            per_joint[name] = _slerp(wxyz_to_xyzw(a), wxyz_to_xyzw(b), frac)
    root_quat = tuple(p.multiplyTransforms((0, 0, 0), _Q_UP, (0, 0, 0), tuple(q))[1]
                      for q in root)
    urdf = _urdf_path()
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf, (0, 0, 0), _Q_UP, globalScaling=_NATIVE_SCALE, useFixedBase=True,
                          flags=p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=cid)
        nj = p.getNumJoints(body, physicsClientId=cid)
        index = {p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j for j in range(nj)}
        order = [index[name] for name in _MOTION_JOINTS]
        targets = tuple(
            [[float(x) for x in per_joint[name][s]] for name in _MOTION_JOINTS]
            for s in range(TABLE_SIZE)
        )
        lo = np.empty(TABLE_SIZE)
        hi = np.empty(TABLE_SIZE)
        for s in range(TABLE_SIZE):
            p.resetBasePositionAndOrientation(body, (0, 0, 0), root_quat[s], physicsClientId=cid)
            p.resetJointStatesMultiDof(body, order, targets[s], physicsClientId=cid)
            boxes = [p.getAABB(body, j, physicsClientId=cid) for j in range(-1, nj)]
            lo[s] = min(b[0][2] for b in boxes)
            hi[s] = max(b[1][2] for b in boxes)
    finally:
        p.disconnect(cid)
    return _Cycle(urdf=urdf, joint_targets=targets, root_quat=root_quat, root_z=-lo,
                  height=float(np.max(hi - lo)), stride=stride)


class Humanoid:
    """One walking person in a pybullet client (kinematic, collides with nothing).

    Args:
        client_id: the pybullet physics client.
        height: metres from the floor to the top of the head at the tallest point of the walk
            cycle (the URDF is scaled to it; the native DeepMimic humanoid is ~1.6 m).
        rgba: colour per part of ``PARTS`` (rgba in [0, 1]); missing parts keep a default
            outfit. Use :func:`random_outfit` with a seeded rng for variety.

    Attributes: ``body_id``, ``height`` (m), ``scale`` (URDF globalScaling), ``stride_length``
    (m walked per cycle; give it to the crowd model so the feet do not slide), ``joint_indices``.

    The person starts hidden (below the floor) until the first :meth:`set_pose`.

    Integration: call :meth:`set_pose` for every person after the physics steps of a control
    period and before rendering. (The first ``stepSimulation`` after loading integrates a new
    humanoid once, shifting its limbs by up to ~1 cm, before it falls asleep for good; the next
    ``set_pose`` undoes it.) Load people once per environment and re-pose / :meth:`hide` them
    on reset rather than reloading: loading costs ~3 ms each (plus ~30 ms once per process to
    calibrate the walk cycle).
    """

    def __init__(
        self,
        client_id: int,
        height: float = 1.7,
        rgba: Mapping[str, Sequence[float]] | None = None,
    ) -> None:
        try:
            height = float(height)
        except (TypeError, ValueError):
            height = math.nan
        if not (math.isfinite(height) and 0.5 <= height <= 2.5):
            raise ValueError(f"height must be metres in [0.5, 2.5], got {height!r}")
        cyc = _walk_cycle()
        self._cid = int(client_id)
        self._cyc = cyc
        self.height = float(height)
        self.scale = _NATIVE_SCALE * self.height / cyc.height
        ratio = self.scale / _NATIVE_SCALE
        self.stride_length = cyc.stride * ratio
        self._root_z = (cyc.root_z * ratio).tolist()
        self.body_id = p.loadURDF(
            cyc.urdf, (0.0, 0.0, -50.0), _Q_UP, globalScaling=self.scale, useFixedBase=True,
            flags=p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=self._cid,
        )
        nj = p.getNumJoints(self.body_id, physicsClientId=self._cid)
        names = [p.getJointInfo(self.body_id, j, physicsClientId=self._cid)[12].decode()
                 for j in range(nj)]
        index = {n: j for j, n in enumerate(names)}
        self.joint_indices = [index[name] for name in _MOTION_JOINTS]
        self._link_parts = [(j, _LINK_PART[n]) for j, n in enumerate(names) if n in _LINK_PART]
        for link in range(-1, nj):
            p.setCollisionFilterGroupMask(self.body_id, link, 0, 0, physicsClientId=self._cid)
        # asleep with wake-up disabled: stepSimulation never integrates it
        p.changeDynamics(self.body_id, -1, activationState=_SLEEP, physicsClientId=self._cid)
        self.set_colors(rgba or {})

    def set_colors(self, rgba: Mapping[str, Sequence[float]]) -> None:
        """Colour the body parts (rgba in [0, 1] per part of ``PARTS``; others: default)."""
        unknown = set(rgba) - set(PARTS)
        if unknown:
            raise ValueError(f"rgba has unknown parts {sorted(unknown)}; valid parts: {PARTS}")
        colors = {**_DEFAULT_OUTFIT, **rgba}
        for part, c in colors.items():
            c = tuple(float(x) for x in c)
            if len(c) not in (3, 4) or not all(0.0 <= x <= 1.0 for x in c):
                raise ValueError(f"rgba[{part!r}] must be 3 or 4 numbers in [0, 1], got {c}")
            colors[part] = c if len(c) == 4 else (*c, 1.0)
        for link, part in self._link_parts:
            p.changeVisualShape(self.body_id, link, rgbaColor=colors[part],
                                physicsClientId=self._cid)

    def set_pose(self, x: float, y: float, heading: float, phase: float) -> None:
        """Stand at (x, y) on the floor (m), facing ``heading`` (rad, world yaw, 0 = +x, CCW),
        with the body in the walk cycle at ``phase`` (cycles; taken modulo 1)."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"set_pose position must be finite, got x={x!r}, y={y!r}")
        if not (math.isfinite(heading) and math.isfinite(phase)):
            raise ValueError(f"set_pose heading and phase must be finite, got {heading!r}, "
                             f"{phase!r}")
        s = int(round((phase % 1.0) * TABLE_SIZE)) % TABLE_SIZE
        qx, qy, qz, qw = self._cyc.root_quat[s]
        cz, sz = math.cos(0.5 * heading), math.sin(0.5 * heading)
        quat = (cz * qx - sz * qy, cz * qy + sz * qx, cz * qz + sz * qw, cz * qw - sz * qz)
        p.resetBasePositionAndOrientation(self.body_id, (x, y, self._root_z[s]), quat,
                                          physicsClientId=self._cid)
        p.resetJointStatesMultiDof(self.body_id, self.joint_indices,
                                   self._cyc.joint_targets[s], physicsClientId=self._cid)

    def hide(self) -> None:
        """Move the person out of sight (50 m below the floor), e.g. when a scene needs fewer."""
        p.resetBasePositionAndOrientation(self.body_id, (0.0, 0.0, -50.0), _Q_UP,
                                          physicsClientId=self._cid)

    def remove(self) -> None:
        """Remove the body from its client."""
        p.removeBody(self.body_id, physicsClientId=self._cid)
