"""Caption-consistency checks: does a motion (joints only) do what its labels say?

`check_motion(joints (T,22,3), labels) -> {"action": bool, "side": bool, ...}` measures the
joints alone (no generator parameters), so it scores corpus motions and generated motions (joints
recovered from features) alike. Conventions: metres, y up, the character faces +z at frame 0,
+x is its left. Heading angles are measured about +y: positive = counterclockwise seen from above
= turning left. Time windows in the labels (`start`, `end`, s) are scaled by the ratio of the
motion's duration to the labelled `duration`, so a generated motion of another length is read at
the same relative times.

Each key is the AND over the labelled actions it applies to; "all" is the AND of all keys."""
from __future__ import annotations

import numpy as np

from .rig import (FPS, HEAD, L_ANKLE, L_FOOT, L_WRIST, NECK, PELVIS, R_ANKLE, R_FOOT, R_WRIST, SIDE,
                  heading, rot_y)

FLOOR_EPS = 0.06        # a foot joint below this height (m above the clip's lowest point) touches
SPEED_RATIO = (0.79, 1.29)   # effector speed / reference: below = slow, above = fast
# 95th percentile of the effector speed (m/s, body frame) of each action at normal pace,
# measured on the built corpus (docs/corpus.md); slow and quick versions sit at ~0.6x / ~1.7x
SPEED_REF = {
    "wave": 5.2, "raise_forward": 3.3, "raise_sideways": 3.7, "raise_overhead": 6.7, "punch": 3.0,
    "reach": 3.6, "point": 3.6, "clap": 3.2, "cross": 2.7, "stretch": 6.2, "kick_forward": 4.1,
    "kick_sideways": 3.4, "knee_raise": 1.2, "squat": 0.6, "bow": 0.5, "bend_over": 1.6,
    "sit_down": 0.45,
}
# locomotion speed (m/s of the pelvis over the ground) at slow / normal / quick pace, forward
LOCO_SPEED = {"walk": (0.7, 1.15, 1.55), "jog": (1.8, 2.2, 2.55), "run": (3.0, 3.5, 4.0)}
DIRECTION_FACTOR = {"forward": 1.0, "backward": 0.6, "left": 0.5, "right": 0.5}


class Motion:
    """Derived measures of one motion."""

    def __init__(self, joints: np.ndarray):
        j = np.asarray(joints, dtype=np.float64)
        if j.ndim != 3 or j.shape[1:] != (22, 3) or len(j) < 4:
            raise ValueError(f"check_motion: joints must be (T>=4, 22, 3), got {j.shape}")
        self.j = j - np.array([0.0, j[:, :, 1].min(), 0.0])
        self.T = len(j)
        th = np.unwrap(heading(self.j))
        k = np.ones(5) / 5
        self.theta = np.convolve(np.pad(th, 2, mode="edge"), k, mode="valid")
        R = rot_y(-self.theta)                                   # world -> heading frame
        rel = self.j - self.j[:, :1] * np.array([1.0, 0.0, 1.0])
        self.local = np.einsum("tij,tkj->tki", R, rel)           # (T,22,3): x left, z fwd, y height

    def win(self, a: dict, labels: dict) -> slice:
        scale = self.T / max(labels["duration"] * FPS + 1, 1)
        i0 = int(np.clip(np.floor(a["start"] * FPS * scale), 0, self.T - 2))
        i1 = int(np.clip(np.ceil(a["end"] * FPS * scale) + 1, i0 + 2, self.T))
        return slice(i0, i1)

    def speed(self, joint: int, w: slice) -> np.ndarray:
        p = self.local[w, joint]
        return np.linalg.norm(np.diff(p, axis=0), axis=-1) * FPS

    def feet_height(self, w: slice) -> np.ndarray:
        """(n, 2) lowest foot joint height per side."""
        y = self.j[w][:, :, 1]
        return np.stack([np.minimum(y[:, L_ANKLE], y[:, L_FOOT]), np.minimum(y[:, R_ANKLE], y[:, R_FOOT])], -1)


def count_bumps(signal: np.ndarray, hi: float = 0.7, lo: float = 0.4) -> int:
    """Number of excursions of `signal` above min + hi * range, each ended by a fall below
    min + lo * range (hysteresis, so a plateau or jitter is not counted twice)."""
    if np.ptp(signal) < 1e-6:
        return 0
    a, b = signal.min() + hi * np.ptp(signal), signal.min() + lo * np.ptp(signal)
    n, armed = 0, True
    for x in signal:
        if armed and x > a:
            n, armed = n + 1, False
        elif not armed and x < b:
            armed = True
    return n


def _speed_class(ratio: float) -> str:
    return "slow" if ratio < SPEED_RATIO[0] else "fast" if ratio > SPEED_RATIO[1] else "normal"


def _arm_does(act: str, L: np.ndarray, s: str) -> bool:
    """Does arm `s` do `act` in the heading-frame joints L (n,22,3) of a window?"""
    S, sg = SIDE[s], SIDE[s]["sign"]
    wr, sh, el = L[:, S["wrist"]], L[:, S["shoulder"]], L[:, S["elbow"]]
    d = wr - sh                                  # shoulder -> wrist
    r = np.linalg.norm(d, axis=-1)
    if act == "wave":
        up = wr[:, 1] > sh[:, 1] - 0.05
        osc = (wr - el)[up, 0]
        crossings = np.sum(np.diff(np.sign(osc - osc.mean())) != 0) if up.sum() > 4 else 0
        return up.mean() > 0.35 and crossings >= 3
    if act == "raise_forward":
        return np.mean((d[:, 2] > 0.4) & (np.abs(d[:, 1]) < 0.2) & (np.abs(d[:, 0]) < 0.25) & (r > 0.45)) > 0.3
    if act == "raise_sideways":
        return np.mean((sg * d[:, 0] > 0.4) & (np.abs(d[:, 1]) < 0.2) & (d[:, 2] < 0.25)) > 0.3
    if act == "raise_overhead":
        return np.mean(wr[:, 1] > L[:, HEAD, 1] + 0.05) > 0.3
    if act == "punch":
        return bool(np.any((d[:, 2] > 0.42) & (np.abs(d[:, 1]) < 0.2) & (r > 0.45)))
    if act == "reach":
        return wr[:, 2].max() > 0.58 and L[:, NECK, 2].max() > 0.1
    if act == "point":
        az = np.degrees(np.arctan2(sg * d[:, 0], d[:, 2]))
        return np.mean((r > 0.42) & (az > 15) & (az < 60) & (np.abs(d[:, 1]) < 0.25)) > 0.3
    if act == "clap":
        gap = np.linalg.norm(L[:, L_WRIST] - L[:, R_WRIST], axis=-1)
        return gap.min() < 0.15 and np.min(L[gap < 0.15, L_WRIST, 2]) > 0.15
    if act == "cross":
        return np.mean((sg * wr[:, 0] < -0.02) & (wr[:, 2] > 0.05)) > 0.3
    if act == "stretch":
        gap = np.linalg.norm(L[:, L_WRIST] - L[:, R_WRIST], axis=-1)
        return np.mean((wr[:, 1] > sh[:, 1] + 0.2) & (gap > 0.7)) > 0.3
    raise ValueError(f"labels: unknown arm action {act!r}")


def _arm(m: Motion, a: dict, w: slice) -> dict:
    """side: the named arm(s) do the action and, for one arm, the other does not."""
    L, act = m.local[w], a["action"]
    if a["side"] not in ("left", "right", "both"):
        raise ValueError(f"labels: arm action {act!r} needs side left/right/both, got {a['side']!r}")
    sides = ["left", "right"] if a["side"] == "both" else [a["side"]]
    does = {s: bool(_arm_does(act, L, s)) for s in ("left", "right")}
    out = {"action": all(does[s] for s in sides)}
    if a["side"] != "both" and act not in ("clap", "cross", "stretch"):
        other = "right" if a["side"] == "left" else "left"
        out["side"] = does[a["side"]] and not does[other]
    eff = [SIDE[s]["wrist"] for s in sides]
    v = max(np.percentile(m.speed(e, w), 95) for e in eff)
    if a.get("speed"):
        out["speed"] = _speed_class(v / SPEED_REF[act]) == a["speed"]
    if a.get("reps"):
        if act == "punch":   # forward reach of the straight arm (a bent guard counts as 0)
            sig = np.max([np.where(np.linalg.norm(L[:, SIDE[s]["wrist"]] - L[:, SIDE[s]["shoulder"]], axis=-1) > 0.42,
                                   L[:, SIDE[s]["wrist"], 2] - L[:, SIDE[s]["shoulder"], 2], 0.0) for s in sides], 0)
        else:
            sig = -np.linalg.norm(L[:, L_WRIST] - L[:, R_WRIST], axis=-1)
        out["reps"] = count_bumps(sig) == a["reps"]
    return out


def _leg(m: Motion, a: dict, w: slice) -> dict:
    s, act = a["side"], a["action"]
    o = {"left": "right", "right": "left"}[s]
    S, O = SIDE[s], SIDE[o]
    L, y = m.local[w], m.j[w][:, :, 1]
    out = {"side": bool(y[:, S["ankle"]].max() > y[:, O["ankle"]].max() + 0.15)}
    sg = S["sign"]
    an = L[:, S["ankle"]]
    if act == "kick_forward":
        ok = np.any((an[:, 2] > 0.3) & (y[:, S["ankle"]] > 0.3))
        sig = y[:, S["ankle"]]
    elif act == "kick_sideways":
        ok = np.any((sg * an[:, 0] > 0.3) & (y[:, S["ankle"]] > 0.25))
        sig = y[:, S["ankle"]]
    elif act == "knee_raise":
        ok = np.any(y[:, S["knee"]] > y[:, S["hip"]] - 0.12)
        sig = y[:, S["knee"]]
    elif act == "stand_on_one_leg":
        feet = m.feet_height(w)
        k = 0 if s == "left" else 1
        ok = np.mean(feet[:, k] > 0.12) > 0.45 and np.mean(feet[:, 1 - k] < FLOOR_EPS) > 0.9
        sig = None
    else:
        raise ValueError(f"labels: unknown leg action {act!r}")
    out["action"] = bool(ok)
    if a.get("speed"):
        v = np.percentile(m.speed(S["ankle"], w), 95)
        out["speed"] = _speed_class(v / SPEED_REF[act]) == a["speed"]
    if a.get("reps") and sig is not None:
        out["reps"] = count_bumps(sig) == a["reps"]
    return out


def _torso_angle(L: np.ndarray) -> np.ndarray:
    t = L[:, NECK] - L[:, PELVIS]
    return np.degrees(np.arctan2(t[:, 2], t[:, 1]))      # forward lean of the trunk


def _body(m: Motion, a: dict, w: slice) -> dict:
    act = a["action"]
    L, J = m.local[w], m.j[w]
    h = J[:, PELVIS, 1]
    feet = m.feet_height(w)
    flight = np.minimum(feet[:, 0], feet[:, 1]) > 0.08
    disp = J[-1, PELVIS] - J[0, PELVIS]
    R0 = rot_y(-m.theta[w][:1])[0]
    d_loc = R0 @ disp
    out = {}
    sig = None
    if act == "squat":
        ok = (h.max() - h.min() > 0.22) and (h[-1] > h.min() + 0.15)
        sig = -h
    elif act in ("jump_in_place", "jump_forward"):
        ok = flight.any() and (d_loc[2] > 0.3 if act == "jump_forward" else np.hypot(d_loc[0], d_loc[2]) < 0.3)
        sig = np.minimum(feet[:, 0], feet[:, 1])
    elif act == "bow":
        ang = _torso_angle(L)
        ok = 22 < ang.max() < 60 and h.min() > 0.75 and ang[-1] < 15
        sig = ang
    elif act == "bend_over":
        ang = _torso_angle(L)
        ok = ang.max() > 60 and h.min() > 0.7
    elif act == "sit_down":
        ok = h[0] > 0.8 and h[-1] < 0.65 and np.all(np.max(feet[-5:], 0) < FLOOR_EPS)
    elif act == "turn":
        dth = np.degrees(m.theta[w][-1] - m.theta[w][0])
        ok = {"left": 60 < dth < 130, "right": -130 < dth < -60, "around": abs(dth) > 140}[a["angle"]]
        ok = ok and np.hypot(d_loc[0], d_loc[2]) < 0.8
    else:
        raise ValueError(f"labels: unknown body action {act!r}")
    out["action"] = bool(ok)
    if a.get("speed"):
        eff = {"bow": HEAD, "bend_over": HEAD}.get(act, PELVIS)
        v = np.percentile(np.linalg.norm(np.diff(J[:, eff], axis=0), axis=-1) * FPS, 95)
        out["speed"] = _speed_class(v / SPEED_REF[act]) == a["speed"]
    if a.get("reps") and sig is not None:
        out["reps"] = count_bumps(sig) == a["reps"]
    return out


def _locomotion(m: Motion, a: dict, w: slice) -> dict:
    J = m.j[w]
    out = {}
    th = m.theta[w]
    dth = np.degrees(th[-1] - th[0])
    n = len(J)
    # velocity in the current heading frame, averaged: forward / sideways
    vel = np.diff(J[:, PELVIS], axis=0) * FPS
    R = rot_y(-th[:-1])
    v_loc = np.einsum("tij,tj->ti", R, vel)
    mid = slice(n // 5, n - n // 5) if n > 10 else slice(0, n - 1)
    vx, vz = v_loc[mid, 0].mean(), v_loc[mid, 2].mean()
    sp = np.hypot(v_loc[:, 0], v_loc[:, 2])
    spd = np.median(sp[sp >= 0.7 * np.percentile(sp, 90)])     # cruising speed (ramps left out)
    d = a["direction"]
    out["direction"] = bool({"forward": vz > 2 * abs(vx) and vz > 0.3, "backward": -vz > 2 * abs(vx) and -vz > 0.2,
                             "left": vx > 2 * abs(vz) and vx > 0.2, "right": -vx > 2 * abs(vz) and -vx > 0.2}[d])
    if a["path"] == "circle":
        out["path"] = bool(dth > 200) if a["turn"] == "counterclockwise" else bool(dth < -200)
    else:
        out["path"] = bool(abs(dth) < 45)
    feet = m.feet_height(w)
    flight = np.mean(np.minimum(feet[mid, 0], feet[mid, 1]) > 0.025)
    g = a["gait"]
    f = DIRECTION_FACTOR[d]
    if g == "walk":
        out["gait"] = bool(flight < 0.03 and spd < 0.5 * f * (LOCO_SPEED["walk"][2] + LOCO_SPEED["jog"][0]))
    else:
        fast_enough = spd > 0.5 * f * (LOCO_SPEED["jog"][2] + LOCO_SPEED["run"][0])
        out["gait"] = bool(flight > 0.05 and (fast_enough if g == "run" else not fast_enough))
    slow, normal, fast = (f * x for x in LOCO_SPEED[g])
    cls = "slow" if spd < np.sqrt(slow * normal) else "fast" if spd > np.sqrt(normal * fast) else "normal"
    out["speed"] = cls == a.get("speed", "normal")
    return out


def _mocap(m: Motion, a: dict, w: slice) -> dict:
    act = a["action"]
    J = m.j[w]
    y = J[:, :, 1]
    feet = m.feet_height(w)
    dth = np.degrees(m.theta[w][-1] - m.theta[w][0])
    disp = np.hypot(*(J[-1, PELVIS] - J[0, PELVIS])[[0, 2]])
    inverted = np.any(y[:, HEAD] < y[:, PELVIS] - 0.1)
    if act == "backflip":
        ok = inverted and np.any(np.minimum(feet[:, 0], feet[:, 1]) > 0.3)
    elif act == "cartwheel":
        ok = np.any(np.minimum(y[:, L_ANKLE], y[:, R_ANKLE]) > y[:, HEAD].min() + 0.3) and np.any(np.max(feet, 1) > 0.8)
    elif act == "crawl":
        ok = np.mean(y[:, PELVIS] < 0.7) > 0.7 and np.mean(y[:, HEAD] < 0.9) > 0.7
    elif act == "dance":
        ok = np.mean(np.linalg.norm(np.diff(m.local[w], axis=0), axis=-1)) * FPS > 0.35
    elif act == "getup":
        ok = y[:4, HEAD].mean() < 0.6 and y[-4:, HEAD].mean() > 1.3
    elif act == "roll":
        ok = y[:, HEAD].min() < 0.5 and disp > 0.5
    elif act == "spin":
        ok = abs(dth) > 270
    elif act == "spinkick":
        ok = abs(dth) > 180 and np.max(feet) > 0.5
    else:
        raise ValueError(f"labels: unknown motion-capture action {act!r}")
    return {"action": bool(ok)}


CATEGORY = {"arm": _arm, "arms": _arm, "leg": _leg, "body": _body, "locomotion": _locomotion, "mocap": _mocap}


def check_motion(joints: np.ndarray, labels: dict) -> dict[str, bool]:
    """joints (T,22,3) in metres, y up; labels as written to labels/NAME.json."""
    for k in ("actions", "composition", "duration"):
        if k not in labels:
            raise ValueError(f"labels: missing field {k!r}")
    m = Motion(joints)
    res: dict[str, bool] = {}
    for a in labels["actions"]:
        cat = a.get("category")
        if cat not in CATEGORY:
            raise ValueError(f"labels: action {a.get('action')!r} has unknown category {cat!r}")
        for k, v in CATEGORY[cat](m, a, m.win(a, labels)).items():
            res[k] = bool(res.get(k, True) and v)
    res["all"] = bool(all(res.values()))
    return res


CONTACT_H = 0.015       # a foot joint within this height (m) of its lowest level in the clip, in
                        # this frame and both neighbours, is in contact with the floor


def plausibility(joints: np.ndarray) -> dict[str, float]:
    """Physical measures of joints (T,22,3), floor at y = 0: the spread of each bone's length (m,
    max over bones), how far any joint goes below the floor (m), and the largest horizontal slide
    (m per frame of 1/20 s) of a foot joint (ankle or toe) in contact in both frames (so the
    touch-down and lift-off frames are not counted as contact)."""
    from .rig import PARENTS
    j = np.asarray(joints, dtype=np.float64)
    bones = np.linalg.norm(j[:, 1:] - j[:, PARENTS[1:]], axis=-1)
    feet = j[:, [L_ANKLE, L_FOOT, R_ANKLE, R_FOOT]]
    y = feet[..., 1]
    low = y < np.maximum(y.min(0), 0.0) + CONTACT_H
    inner = low.copy()
    inner[1:-1] = low[:-2] & low[1:-1] & low[2:]
    contact = inner[1:] & inner[:-1]
    slide = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1)
    return {"bone_spread": float(np.ptp(bones, axis=0).max()),
            "below_floor": float(max(0.0, -j[..., 1].min())),
            "foot_slide": float(slide[contact].max()) if contact.any() else 0.0}
