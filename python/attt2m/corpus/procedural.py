"""Procedural motions on the t2m body: a `Timeline` of actions (locomotion, steps, arm, leg and
whole-body actions) rendered to joints (T,22,3) in metres, y up, facing +z at frame 0.

Legs are placed by footsteps (a planted foot does not move) and two-bone IK; the spine, head and
arms by bone directions, so every bone keeps its t2m length exactly. Arm actions are poses in the
chest frame blended over the base arms (rest or walking swing) with eased envelopes, so they layer
over any base, procedural or motion capture (`layer_arm`).

A `Style` is how one person does it: posture and sway of the limbs that are not acting, the
amplitude, aim and tempo of the action, when in its window it starts and ends, arm swing and
cadence in locomotion. It is drawn per clip from its own random stream, so a corpus without styles
(variety 0) is drawn exactly as before."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .rig import (ANKLE_H, BONE, FOOT_PITCH, FPS, L_ANKLE, L_COLLAR, L_ELBOW, L_FOOT, L_HIP,
                  L_KNEE, L_SHOULDER, L_WRIST, NECK, R_ANKLE, R_COLLAR, R_ELBOW, R_FOOT, R_HIP,
                  R_KNEE, R_SHOULDER, R_WRIST, SIDE, SPINE1, SPINE2, SPINE3, HEAD, apply,
                  envelope, rot_x, rot_y, rot_z, smoothstep, two_bone_ik, unit)

H_STAND = 0.935                     # pelvis height standing (knees very slightly bent)
LEG = {"left": BONE[L_KNEE] + BONE[L_ANKLE], "right": BONE[R_KNEE] + BONE[R_ANKLE]}
# pelvis -> hip in the heading frame: out, down and slightly back (as in the t2m rest skeleton)
HIP_OFF = {s: BONE[j] * unit(np.array([0.6 * g, -0.78, -0.1])) for s, j, g in (("left", L_HIP, 1.0), ("right", R_HIP, -1.0))}
SPEED_SCALE = {"slow": 1.6, "normal": 1.0, "fast": 0.6}   # duration factor of an action

# gait: speed (m/s) per speed word, cycle period (s), duty factor, foot lift, bob, arm swing,
# elbow flexion, torso lean (rad)
GAITS = {
    "walk": dict(speed={"slow": 0.7, "normal": 1.15, "fast": 1.55}, period={"slow": 1.35, "normal": 1.1, "fast": 0.95},
                 duty=0.62, lift=0.08, bob=0.022, swing=0.35, elbow=0.35, lean=0.03),
    "jog": dict(speed={"slow": 1.8, "normal": 2.2, "fast": 2.55}, period={"slow": 0.82, "normal": 0.76, "fast": 0.7},
                duty=0.35, lift=0.14, bob=0.04, swing=0.5, elbow=1.35, lean=0.1),
    "run": dict(speed={"slow": 3.0, "normal": 3.5, "fast": 4.0}, period={"slow": 0.74, "normal": 0.68, "fast": 0.62},
                duty=0.3, lift=0.2, bob=0.05, swing=0.7, elbow=1.5, lean=0.18),
}
BACKWARD_SPEED = 0.6    # backward and sideways locomotion goes at this fraction of the speed
SIDEWAYS_SPEED = 0.5

# arm key poses in the chest frame (x = the character's left, y = up, z = forward); `s` = +1 for
# the left arm, -1 for the right arm: (upper arm direction, forearm direction)
def _pose(s: float, name: str):
    P = {
        "rest": ((0.12 * s, -1.0, 0.05), (0.08 * s, -0.95, 0.3)),
        "raise_forward": ((0.05 * s, 0.0, 1.0), (0.03 * s, 0.05, 1.0)),
        "raise_sideways": ((s, 0.0, 0.05), (s, 0.05, 0.05)),
        "raise_overhead": ((0.2 * s, 1.0, 0.05), (0.1 * s, 1.0, 0.0)),
        "wave": ((0.75 * s, 0.4, 0.3), (0.15 * s, 1.0, 0.25)),
        "guard": ((0.3 * s, -0.75, 0.55), (-0.3 * s, 0.75, 0.6)),
        "punch": ((-0.12 * s, 0.08, 1.0), (-0.12 * s, 0.08, 1.0)),
        "reach": ((0.08 * s, 0.3, 1.0), (0.05 * s, 0.3, 1.0)),
        "point": ((0.6 * s, 0.12, 0.8), (0.65 * s, 0.18, 0.75)),
        "clap_open": ((0.1 * s, -0.3, 0.95), (0.45 * s, 0.3, 0.85)),
        "clap_closed": ((0.1 * s, -0.3, 0.95), (-0.75 * s, 0.3, 0.6)),
        "cross": ((-0.15 * s, -0.7, 0.7), (-1.0 * s, 0.12 + 0.08 * s, 0.05 + 0.05 * s)),
        "stretch": ((0.55 * s, 0.85, 0.0), (0.55 * s, 0.85, -0.05)),
    }[name]
    return unit(np.array(P[0], float)), unit(np.array(P[1], float))


HOLDS = {"raise_forward", "raise_sideways", "raise_overhead", "reach", "point", "stretch", "cross"}


@dataclass(frozen=True)
class Style:
    """How one person performs a motion, within its labels (speed word, repetitions, side)."""
    lean: float = 0.0                 # torso forward bend offset (rad)
    side_lean: float = 0.0            # torso roll offset (rad)
    twist: float = 0.0                # chest yaw offset (rad)
    crouch: float = 0.0               # pelvis lower by (m): softer knees
    sway: float = 0.0                 # sideways weight shift amplitude (m)
    sway_hz: float = 0.25
    sway_phase: float = 0.0
    arm_out: tuple = (0.0, 0.0)       # (left, right): resting upper arm away from the body (rad)
    arm_fwd: tuple = (0.0, 0.0)       # resting upper arm forward (rad)
    elbow: tuple = (0.0, 0.0)         # extra resting elbow flexion (rad)
    head: tuple = (0.0, 0.0)          # head pitch (down), yaw (rad)
    aim: tuple = (0.0, 0.0)           # acting arm key poses: elevation, outward azimuth (rad)
    tempo: float = 1.0                # pace of ramps and waving (> 1 quicker), within the speed word
    amplitude: float = 1.0            # size of the movement; amplitude * tempo stays near 1
    delay: float = 0.0                # share of a held action's window before it starts
    early: float = 0.0                # share of the window it ends early
    beats: tuple = (0.0, 0.0, 0.0)    # repetition lengths: relative changes, each in [-1, 1] * 0.06
    cadence: float = 1.0              # locomotion step period factor (stride length at the same speed)
    swing: float = 1.0                # locomotion arm swing factor

    @staticmethod
    def draw(rng: np.random.Generator, scale: float = 1.0) -> "Style":
        """A random person; `scale` multiplies every offset (1 = the built-in corpus's variety)."""
        g = lambda sd, lim: scale * float(np.clip(rng.normal(0.0, sd), -lim, lim))
        u = lambda lo, hi: scale * float(rng.uniform(lo, hi))
        tempo = 1.0 + g(0.05, 0.08)
        amplitude = float(np.clip(1.0 + g(0.12, 0.2), 0.88 / tempo, 1.14 / tempo))
        return Style(lean=g(0.04, 0.08), side_lean=g(0.03, 0.06), twist=g(0.06, 0.12),
                     crouch=u(0.0, 0.04), sway=u(0.0, 0.03), sway_hz=float(rng.uniform(0.15, 0.4)),
                     sway_phase=float(rng.uniform(0, 2 * np.pi)),
                     arm_out=(u(-0.04, 0.2), u(-0.04, 0.2)), arm_fwd=(g(0.12, 0.25), g(0.12, 0.25)),
                     elbow=(u(0.0, 0.6), u(0.0, 0.6)), head=(g(0.15, 0.3), g(0.15, 0.3)),
                     aim=(g(0.08, 0.15), g(0.08, 0.15)), tempo=tempo, amplitude=amplitude,
                     delay=u(0.0, 0.12), early=u(0.0, 0.06),
                     beats=tuple(scale * 0.06 * float(x) for x in rng.uniform(-1, 1, 3)),
                     cadence=1.0 + g(0.05, 0.08), swing=1.0 + g(0.25, 0.4))

    def aimed(self, v: np.ndarray, s: float) -> np.ndarray:
        """A chest-frame key-pose direction (3,) raised by aim[0] and turned outward by aim[1] (arm sign s)."""
        return apply(rot_y(np.array([s * self.aim[1]])) @ rot_x(np.array([-self.aim[0]])), v)[0]

    def window(self, t0: float, t1: float) -> tuple[float, float]:
        """A held action's window: it starts a little late and may end a little early."""
        d = t1 - t0
        return t0 + self.delay * d, t1 - self.early * d


def posture(joints: np.ndarray, style: Style) -> np.ndarray:
    """Joints (T,22,3) of any motion with the style's arm and head offsets, in the chest frame (each
    arm's upper arm and forearm turned by the same rotation, the head about the neck); bone lengths
    kept. For motion capture, which has no resting arm of its own to move."""
    j = joints.copy()
    C = chest_frame(j)                                        # (T,3,3): left, up, forward columns
    for side, k in (("left", 0), ("right", 1)):
        S = SIDE[side]
        s = S["sign"]
        R = rot_y(np.array([s * style.arm_out[k] * 0.5])) @ rot_x(np.array([-style.arm_fwd[k]])) \
            @ rot_z(np.array([-s * style.arm_out[k]]))
        u = np.einsum("tji,tj->ti", C, j[:, S["elbow"]] - j[:, S["shoulder"]])      # chest coordinates
        f = np.einsum("tji,tj->ti", C, j[:, S["wrist"]] - j[:, S["elbow"]])
        j[:, S["elbow"]] = j[:, S["shoulder"]] + apply(C, apply(np.repeat(R, len(j), 0), u))
        j[:, S["wrist"]] = j[:, S["elbow"]] + apply(C, apply(np.repeat(R, len(j), 0), f))
    Rh = np.repeat(rot_y(np.array([style.head[1]])) @ rot_x(np.array([style.head[0]])), len(j), 0)
    h = np.einsum("tji,tj->ti", C, j[:, HEAD] - j[:, NECK])
    j[:, HEAD] = j[:, NECK] + apply(C, apply(Rh, h))
    return j


def slerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit vectors a, b (T,3), weight w (T,): rotate a towards b by the fraction w of the angle."""
    a, b = unit(a), unit(b)
    ang = np.arccos(np.clip(np.sum(a * b, -1), -1.0, 1.0))[:, None]
    s = np.sin(ang)
    small = s[:, 0] < 1e-4
    wa = np.where(small[:, None], (1 - w)[:, None], np.sin((1 - w)[:, None] * ang) / np.maximum(s, 1e-9))
    wb = np.where(small[:, None], w[:, None], np.sin(w[:, None] * ang) / np.maximum(s, 1e-9))
    return unit(wa * a + wb * b)


def chest_frame(joints: np.ndarray) -> np.ndarray:
    """joints (T,22,3) -> (T,3,3) whose columns are the chest's left, up and forward axes."""
    up = unit(joints[:, NECK] - joints[:, SPINE1])
    left = joints[:, L_COLLAR] - joints[:, R_COLLAR]
    left = unit(left - np.sum(left * up, -1, keepdims=True) * up)
    return np.stack([left, up, np.cross(left, up)], axis=-1)


def layer_arm(joints: np.ndarray, side: str, upper: np.ndarray, fore: np.ndarray,
              w: np.ndarray) -> np.ndarray:
    """Blend one arm of `joints` (T,22,3) towards the chest-frame directions upper, fore (T,3)
    with weight w (T,); the shoulder stays, the elbow and wrist keep their bone lengths."""
    S = SIDE[side]
    out = joints.copy()
    C = chest_frame(joints)
    up_w, fo_w = apply(C, upper), apply(C, fore)
    base_u = unit(joints[:, S["elbow"]] - joints[:, S["shoulder"]])
    base_f = unit(joints[:, S["wrist"]] - joints[:, S["elbow"]])
    u, f = slerp(base_u, up_w, w), slerp(base_f, fo_w, w)
    out[:, S["elbow"]] = out[:, S["shoulder"]] + BONE[S["elbow"]] * u
    out[:, S["wrist"]] = out[:, S["elbow"]] + BONE[S["wrist"]] * f
    return out


@dataclass
class Step:
    t_lift: float
    t_land: float
    t_ref: float          # the landing spot is under the hip at this time
    lift: float           # apex height of the swing (m)
    shape: float = 1.0    # exponent of the swing arc: 1 = parabola, < 1 = quick lift-off (running)


@dataclass
class Timeline:
    """Channels of one motion of `n` frames at 20 fps; actions write into them, `render` draws."""
    n: int
    rng: np.random.Generator
    v: np.ndarray = None           # (T,2) commanded velocity in the heading frame (x left, z fwd)
    omega: np.ndarray = None       # (T,) yaw rate, rad/s (+ = counterclockwise from above)
    shift: np.ndarray = None       # (T,2) extra heading-frame displacement of the body (jumps)
    dh: np.ndarray = None          # (T,) pelvis height offset
    dz: np.ndarray = None          # (T,) pelvis forward offset (heading frame, from the feet)
    dx: np.ndarray = None          # (T,) pelvis sideways offset
    pitch: np.ndarray = None       # (T,) torso forward bend (rad)
    roll: np.ndarray = None        # (T,) torso sideways lean
    twist: np.ndarray = None       # (T,) chest yaw relative to the pelvis
    swing: np.ndarray = None       # (T,) arm swing amplitude (rad) used by the locomotion
    elbow: np.ndarray = None       # (T,) elbow flexion of the base arms
    steps: dict = field(default_factory=lambda: {"left": [], "right": []})
    leg_offset: dict = None        # side -> (T,3) heading-frame offset of the ankle target
    leg_w: dict = None             # side -> (T,) weight of that offset
    foot_pitch: dict = None        # side -> (T,) extra toe-down pitch
    arms: list = field(default_factory=list)   # (side, upper (T,3), fore (T,3), w (T,))
    bob: list = field(default_factory=list)    # (t0, t1, gait) for pelvis bobbing
    style: Style | None = None     # how this person does it; None = the plain procedural motion
    acting: dict = field(default_factory=lambda: {"left": [], "right": []})   # side -> arm action windows

    def jit(self, x: float, rel: float) -> float:
        """x scaled by a random factor in [1 - rel, 1 + rel]: per-motion style variety."""
        return x * float(self.rng.uniform(1 - rel, 1 + rel))

    def jit_dir(self, v: np.ndarray, angle: float = 0.08) -> np.ndarray:
        """A unit direction tilted by about `angle` rad in a random direction."""
        return unit(v + self.rng.normal(0.0, angle / np.sqrt(3), 3))

    def __post_init__(self):
        z = lambda *s: np.zeros((self.n,) + s)
        self.v, self.omega, self.shift = z(2), z(), z(2)
        self.dh, self.dz, self.dx, self.pitch, self.roll, self.twist = z(), z(), z(), z(), z(), z()
        self.swing, self.elbow = z(), np.full(self.n, 0.25)
        self.leg_offset = {s: z(3) for s in ("left", "right")}
        self.leg_w = {s: z() for s in ("left", "right")}
        self.foot_pitch = {s: z() for s in ("left", "right")}
        self.t = np.arange(self.n) / FPS

    @property
    def duration(self) -> float:
        return (self.n - 1) / FPS

    # ---------------------------------------------------------------- locomotion and steps
    def locomotion(self, t0: float, t1: float, gait: str, direction: str, speed: str,
                   turn_rate: float = 0.0) -> None:
        """Move between t0 and t1 (eased in and out) with footsteps; direction forward, backward,
        left, right (sideways); turn_rate (rad/s) bends the path (a circle)."""
        g = GAITS[gait]
        v = self.jit(g["speed"][speed], 0.04)
        d = {"forward": (0.0, 1.0), "backward": (0.0, -BACKWARD_SPEED),
             "left": (SIDEWAYS_SPEED, 0.0), "right": (-SIDEWAYS_SPEED, 0.0)}[direction]
        period = self.jit(g["period"][speed], 0.05) * (1.15 if direction in ("left", "right") else 1.0)
        if self.style:
            period *= self.style.cadence
        ramp = min(0.6, (t1 - t0) / 4) * (1.0 if gait == "walk" else 1.4)
        w = envelope(self.t, t0, t1, ramp)
        self.v += w[:, None] * v * np.array(d)
        self.omega += w * turn_rate
        self.pitch += w * g["lean"] * (1 if direction == "forward" else -0.3 if direction == "backward" else 0)
        self.swing += w * self.jit(g["swing"], 0.2) * (1.0 if direction in ("forward", "backward") else 0.3) \
            * (self.style.swing if self.style else 1.0)
        self.elbow += w * (g["elbow"] - 0.25)
        lift = self.jit(g["lift"], 0.15) if gait == "walk" else g["lift"] * float(self.rng.uniform(1.0, 1.15))
        self._stepping(t0, t1, period, g["duty"], lift, 1.0 if gait == "walk" else 0.5)
        self.bob.append((t0, t1, gait, period))

    def turn(self, t0: float, t1: float, angle: float) -> None:
        """Turn in place by `angle` rad (+ = left / counterclockwise) stepping."""
        tt = np.clip((self.t - t0) / (t1 - t0), 0, 1)
        rate = np.gradient(smoothstep(tt), self.t) * angle
        self.omega += rate
        n_steps = max(2, int(np.ceil(abs(angle) / 0.8)))
        period = max(0.7, 2 * (t1 - t0) / (n_steps + 1))
        self._stepping(t0, t1, period, 0.6, 0.06)

    def _stepping(self, t0: float, t1: float, period: float, duty: float, lift: float,
                  shape: float = 1.0) -> None:
        first = self.rng.choice(["left", "right"])
        other = "right" if first == "left" else "left"
        swing = (1 - duty) * period
        for side, off in ((first, 0.0), (other, period / 2)):
            k = 0
            while True:
                lift_t = t0 + 0.05 + off + k * period
                if lift_t > t1 - 0.05:
                    break
                land_t = lift_t + swing
                self.steps[side].append(Step(lift_t, land_t, min(land_t + duty * period / 2, t1), lift, shape))
                k += 1

    def jump(self, t0: float, forward: float) -> float:
        """One jump starting at t0 (crouch, flight, landing), `forward` metres; returns its end."""
        crouch, flight, land = 0.35, 0.42, 0.35
        apex = 9.81 * flight ** 2 / 8
        ta, tb = t0 + crouch, t0 + crouch + flight
        t = self.t
        self.dh -= 0.13 * envelope(t, t0, ta + 0.05, crouch * 0.9) + 0.13 * envelope(t, tb - 0.05, tb + land, land * 0.5)
        u = np.clip((t - ta) / flight, 0, 1)
        self.dh += np.where((t > ta) & (t < tb), 4 * apex * u * (1 - u), 0.0)
        self.shift[:, 1] += forward * np.clip(u, 0, 1)
        self.pitch += 0.25 * envelope(t, t0, ta + 0.05, crouch * 0.9) + 0.2 * envelope(t, tb - 0.05, tb + land, land * 0.5)
        for s in ("left", "right"):
            self.steps[s].append(Step(ta, tb, tb, apex))
        for s, sg in (("left", 1.0), ("right", -1.0)):
            U, F = _pose(sg, "raise_forward")
            self.arms.append((s, np.tile(U, (self.n, 1)), np.tile(F, (self.n, 1)),
                              0.6 * envelope(t, t0 + crouch * 0.6, tb + 0.1, 0.25)))
        return tb + land

    # ---------------------------------------------------------------- arms
    def arm(self, t0: float, t1: float, side: str, action: str, speed: str | None, reps: int) -> None:
        """One arm action for one arm between t0 and t1 (speed None = normal pace)."""
        speed = speed or "normal"
        s = SIDE[side]["sign"]
        t = self.t
        st = self.style
        ramp = 0.3 * SPEED_SCALE[speed]
        if st and action in HOLDS | {"wave"}:
            t0, t1 = st.window(t0, t1)
            ramp /= st.tempo
        if action in HOLDS:
            U, F = _pose(s, action)
            U, F = self.jit_dir(U), self.jit_dir(F)
            if st:
                U, F = st.aimed(U, s), st.aimed(F, s)
        elif action == "wave":
            freq = self.jit(1.6, 0.08) / SPEED_SCALE[speed]
            amp = self.jit(0.55, 0.15)
            U = self.jit_dir(_pose(s, "wave")[0])
            if st:
                freq, amp, U = freq * st.tempo, amp * st.amplitude, st.aimed(U, s)
            a = amp * np.sin(2 * np.pi * freq * (t - t0)) * smoothstep((t - t0) / 0.5)
            F = unit(np.stack([s * np.sin(a) + 0.1 * s, np.cos(a), np.full(self.n, 0.25)], -1))
        elif action in ("punch", "clap"):
            a_key, b_key = ("guard", "punch") if action == "punch" else ("clap_open", "clap_closed")
            A, B = [tuple(self.jit_dir(v, 0.05) for v in _pose(s, k)) for k in (a_key, b_key)]
            p = self._pulses(t0 + ramp, t1 - ramp, reps, sharp=(action == "punch"))
            U, F = slerp(np.tile(A[0], (self.n, 1)), np.tile(B[0], (self.n, 1)), p), \
                slerp(np.tile(A[1], (self.n, 1)), np.tile(B[1], (self.n, 1)), p)
            if action == "punch":
                self.twist += -s * 0.25 * p   # the chest turns into the punch
        else:
            raise ValueError(f"unknown arm action {action!r}")
        w = envelope(t, t0, t1, ramp)
        self.acting[side].append((t0, t1))
        if action == "reach":
            self.pitch += 0.5 * w
            self.dz -= 0.06 * w
        if action == "stretch":
            self.pitch -= 0.12 * w
        U, F = np.broadcast_to(U, (self.n, 3)).copy(), np.broadcast_to(F, (self.n, 3)).copy()
        self.arms.append((side, U, F, w))

    def _pulses(self, t0: float, t1: float, reps: int, sharp: bool) -> np.ndarray:
        """reps bumps 0 -> 1 -> 0 evenly in [t0, t1]; sharp = fast out, slower back."""
        out = np.zeros(self.n)
        periods = np.full(reps, (t1 - t0) / reps)
        starts = t0 + np.arange(reps) * periods
        if self.style and reps > 1:          # uneven beats, the same total
            periods = periods * (1.0 + np.array(self.style.beats[:reps]))
            periods *= (t1 - t0) / periods.sum()
            starts = t0 + np.concatenate([[0.0], np.cumsum(periods)[:-1]])
        for a, period in zip(starts, periods):
            u = np.clip((self.t - a) / period, 0, 1)
            if sharp:
                bump = np.where(u < 0.3, smoothstep(u / 0.3), smoothstep((1 - u) / 0.55))
                bump = np.where(u >= 0.45, bump, np.minimum(1.0, bump))
            else:
                bump = np.sin(np.pi * u) ** 2
            out = np.maximum(out, np.where((u > 0) & (u < 1), bump, 0.0))
        return out

    # ---------------------------------------------------------------- legs
    def leg(self, t0: float, t1: float, side: str, action: str, reps: int) -> None:
        s = SIDE[side]["sign"]
        t = self.t
        w_env = envelope(t, t0, t1, 0.35)
        if action == "stand_on_one_leg":
            target, p = np.array([0.0, 0.32, -0.18]), w_env
            self.arms.append(("left", np.tile(_pose(1, "raise_sideways")[0], (self.n, 1)),
                              np.tile(_pose(1, "raise_sideways")[1], (self.n, 1)), 0.35 * w_env))
            self.arms.append(("right", np.tile(_pose(-1, "raise_sideways")[0], (self.n, 1)),
                              np.tile(_pose(-1, "raise_sideways")[1], (self.n, 1)), 0.35 * w_env))
        else:
            target = {"kick_forward": np.array([0.0, 0.5, 0.68]),
                      "kick_sideways": np.array([0.62 * s, 0.42, 0.05]),
                      "knee_raise": np.array([0.0, 0.42, 0.18])}[action] * self.jit(1.0, 0.07)
            if self.style:
                target = target * float(np.clip(self.style.amplitude, 0.95, 1.05))
            p = self._pulses(t0 + 0.25, t1 - 0.25, reps, sharp=action.startswith("kick"))
            if action == "kick_forward":
                self.pitch -= 0.12 * p
        self.leg_offset[side] += target[None] * np.where(p[:, None] > 0, 1.0, 0.0)
        self.leg_w[side] = np.maximum(self.leg_w[side], p)
        self.foot_pitch[side] += -0.5 * p if action.startswith("kick") else 0.4 * p
        self.dx += -s * 0.07 * w_env          # weight over the standing foot
        self.dh -= 0.02 * w_env

    # ---------------------------------------------------------------- whole body
    def squat(self, t0: float, t1: float, reps: int) -> None:
        p = self._pulses(t0, t1, reps, sharp=False)
        self.dh -= self.jit(0.36, 0.1) * p * (float(np.clip(self.style.amplitude, 0.9, 1.1)) if self.style else 1.0)
        self.dz -= 0.13 * p
        self.pitch += 0.5 * p
        for s, sg in (("left", 1.0), ("right", -1.0)):
            U, F = _pose(sg, "raise_forward")
            self.arms.append((s, np.tile(U, (self.n, 1)), np.tile(F, (self.n, 1)), 0.7 * p))

    def bow(self, t0: float, t1: float, reps: int) -> None:
        p = self._pulses(t0, t1, reps, sharp=False)
        self.pitch += self.jit(0.65, 0.1) * p * (float(np.clip(self.style.amplitude, 0.92, 1.08)) if self.style else 1.0)
        self.dz -= 0.06 * p

    def bend_over(self, t0: float, t1: float, speed: str) -> None:
        ramp = 0.6 * SPEED_SCALE[speed]
        if self.style:
            (t0, t1), ramp = self.style.window(t0, t1), ramp / self.style.tempo
        w = envelope(self.t, t0, t1, ramp)
        bend = self.jit(1.3, 0.06)
        if self.style:      # deeper, never shallower; a person leaning back bends that much further
            bend = bend * float(np.clip(self.style.amplitude, 1.0, 1.12)) - min(self.style.lean, 0.0)
        self.pitch += bend * w
        self.dz -= 0.16 * w
        self.dh -= 0.03 * w

    def sit_down(self, t0: float, t1: float) -> None:
        """Sit down on an (invisible) chair starting at t0 over t1 - t0 s; stays seated."""
        u = smoothstep((self.t - t0) / (t1 - t0))
        self.dh -= (H_STAND - 0.5) * u
        self.dz -= 0.32 * u
        self.pitch += 0.15 * u + 0.45 * np.sin(np.pi * np.clip((self.t - t0) / (t1 - t0), 0, 1))

    # ---------------------------------------------------------------- rendering
    def render(self) -> np.ndarray:
        n, t = self.n, self.t
        sty = self.style
        bend, tilt, twist, dx, dh = self.pitch, self.roll, self.twist, self.dx, self.dh   # torso, pelvis
        if sty:
            bend, tilt, twist = bend + sty.lean, tilt + sty.side_lean, twist + sty.twist
            dx = dx + sty.sway * np.sin(2 * np.pi * sty.sway_hz * t + sty.sway_phase)
            dh = dh - sty.crouch
        theta = np.cumsum(self.omega) / FPS
        theta -= theta[0]
        Ry = rot_y(theta)
        vel = apply(Ry, np.stack([self.v[:, 0], np.zeros(n), self.v[:, 1]], -1))
        root = np.cumsum(vel, 0) / FPS
        root -= root[0]
        root += apply(Ry, np.stack([self.shift[:, 0], np.zeros(n), self.shift[:, 1]], -1))

        width = self.jit(0.09, 0.12)

        def stand_spot(side, i):
            return root[i] + Ry[i] @ np.array([SIDE[side]["sign"] * width, 0.0, 0.0])

        ankles, yaw_f, lifted = {}, {}, {}
        for side in ("left", "right"):
            A = np.zeros((n, 3))
            Y = np.zeros(n)
            L = np.zeros(n)
            pos, yaw, last = stand_spot(side, 0), 0.0, 0
            for st in sorted(self.steps[side], key=lambda s: s.t_lift):
                i0 = int(np.clip(round(st.t_lift * FPS), 0, n - 1))
                i1 = int(np.clip(round(st.t_land * FPS), i0 + 1, n - 1))
                A[last:i0 + 1], Y[last:i0 + 1] = pos, yaw
                ir = int(np.clip(round(st.t_ref * FPS), 0, n - 1))
                new, new_yaw = stand_spot(side, ir), theta[ir]
                u = (np.arange(i0, i1 + 1) - i0) / max(i1 - i0, 1)
                A[i0:i1 + 1] = pos + (new - pos) * smoothstep(u)[:, None]
                L[i0:i1 + 1] = st.lift * (4 * u * (1 - u)) ** st.shape
                Y[i0:i1 + 1] = yaw + (new_yaw - yaw) * smoothstep(u)
                pos, yaw, last = new, new_yaw, i1
            A[last:], Y[last:] = pos, yaw
            A[:, 1] = ANKLE_H + L
            # leg actions: offset of the ankle target in the heading frame
            off = apply(rot_y(Y), self.leg_offset[side]) * self.leg_w[side][:, None]
            A = A + off
            ankles[side], yaw_f[side], lifted[side] = A, Y, L + off[:, 1]

        # pelvis: over the feet, offset by the actions, bobbing with the gait, limited by reach
        h = H_STAND + dh
        for t0, t1, gait, period in self.bob:
            w = envelope(t, t0, t1, 0.5)
            g = GAITS[gait]
            phase = 4 * np.pi * (t - t0) / period
            h += w * g["bob"] * (np.cos(phase) if gait == "walk" else -np.cos(phase)) - w * 0.02 * (gait != "walk")
        pelvis = root + apply(Ry, np.stack([dx, np.zeros(n), self.dz], -1))
        hips = {s: pelvis + apply(Ry, HIP_OFF[s]) for s in ankles}

        def limit(h, k):   # the pelvis no higher than the legs reach
            for s in ankles:
                dxz = np.linalg.norm((ankles[s] - hips[s])[:, [0, 2]], axis=-1)
                reach = np.sqrt(np.maximum((k * LEG[s]) ** 2 - dxz ** 2, 0.04))
                h = np.minimum(h, ankles[s][:, 1] + reach - HIP_OFF[s][1])
            return h
        for _ in range(2):
            h = np.convolve(np.pad(limit(h, 0.985), 2, mode="edge"), np.array([1, 2, 3, 2, 1]) / 9.0, mode="valid")
        h = limit(h, 0.99)
        pelvis[:, 1] = h
        for s in hips:
            hips[s][:, 1] = h + HIP_OFF[s][1]

        J = np.zeros((n, 22, 3))
        J[:, 0] = pelvis
        fwd = apply(Ry, np.array([0.0, 0.0, 1.0]))
        for s, (hip, knee, ankle, foot) in (("left", (L_HIP, L_KNEE, L_ANKLE, L_FOOT)),
                                           ("right", (R_HIP, R_KNEE, R_ANKLE, R_FOOT))):
            J[:, hip] = hips[s]
            pole = fwd + apply(Ry, np.array([SIDE[s]["sign"] * 0.15, 0.0, 0.0]))
            J[:, knee], J[:, ankle] = two_bone_ik(hips[s], ankles[s], BONE[knee], BONE[ankle], pole)
            lift = np.clip(lifted[s] / 0.1, 0, 1)
            pitch = FOOT_PITCH + 0.25 * lift + self.foot_pitch[s]
            toe = np.stack([np.zeros(n), -np.sin(pitch), np.cos(pitch)], -1)
            J[:, foot] = J[:, ankle] + BONE[foot] * apply(rot_y(yaw_f[s]), toe)

        # spine, head, collars, shoulders: fixed directions in a bent / leaning / twisted torso
        spine = [(SPINE1, (0, 0.95, -0.3), 0.55), (SPINE2, (0, 0.98, 0.2), 0.8), (SPINE3, (0, 1, 0.05), 1.0),
                 (NECK, (0, 0.97, 0.1), 1.0), (HEAD, (0, 0.85, 0.5), 1.0)]
        for j, d, k in spine:
            R = Ry @ rot_y(twist * k) @ rot_x(bend * k) @ rot_z(tilt * k)
            if sty and j == HEAD:
                R = R @ rot_y(np.full(n, sty.head[1])) @ rot_x(np.full(n, sty.head[0]))
            parent = {SPINE1: 0, SPINE2: SPINE1, SPINE3: SPINE2, NECK: SPINE3, HEAD: NECK}[j]
            J[:, j] = J[:, parent] + BONE[j] * apply(R, unit(np.array(d, float)))
        Rc = Ry @ rot_y(twist) @ rot_x(bend) @ rot_z(tilt)
        for s, (collar, shoulder, elbow, wrist) in (("left", (L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST)),
                                                   ("right", (R_COLLAR, R_SHOULDER, R_ELBOW, R_WRIST))):
            sg = SIDE[s]["sign"]
            J[:, collar] = J[:, SPINE3] + BONE[collar] * apply(Rc, unit(np.array([0.53 * sg, 0.85, -0.05])))
            J[:, shoulder] = J[:, collar] + BONE[shoulder] * apply(Rc, unit(np.array([0.88 * sg, -0.44, -0.12])))
            # base arms hang in the heading frame (gravity), swinging against the other leg
            other = ankles["right" if s == "left" else "left"]
            lead = np.sum((other - pelvis) * fwd, -1)
            a = np.clip(self.swing * lead / 0.35, -0.9, 0.9)
            out, flex = 0.0, self.elbow
            if sty:     # this person's resting arm, relaxed to the plain one around its own actions
                k = 0 if s == "left" else 1
                rest = 1.0 - np.max([envelope(t, t0 - 0.8, t1 + 0.8, 0.7) for t0, t1 in self.acting[s]] + [np.zeros(n)], 0)
                a, out, flex = a + rest * sty.arm_fwd[k], rest * sty.arm_out[k], flex + rest * sty.elbow[k]
            upper = np.stack([(0.12 + out) * sg * np.ones(n), -np.cos(a), np.sin(a)], -1)
            fore = np.stack([(0.08 + 0.5 * out) * sg * np.ones(n), -np.cos(a + flex), np.sin(a + flex)], -1)
            J[:, elbow] = J[:, shoulder] + BONE[elbow] * unit(apply(Ry, upper))
            J[:, wrist] = J[:, elbow] + BONE[wrist] * unit(apply(Ry, fore))
        for side, U, F, w in self.arms:
            J = layer_arm(J, side, U, F, w)
        return J
