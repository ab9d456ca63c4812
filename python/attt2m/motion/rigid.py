"""The rigid skeleton a decoded motion is shown with: rotations solved from joint positions, forward
kinematics with constant bone lengths, and foot locking with a two-bone leg IK.

A decoded motion's joints (`features.recover_joints`) are 22 free points: its bones stretch and its
feet slide. `rigid_joints` keeps each bone's direction and gives it the rig's length; `lock_feet`
holds a foot joint still while its contact channel says it is down. Everything here is float64
arithmetic written out component by component (no BLAS, no pairwise sums), in the same order as
web/src/kinematics.ts, so both give the same bits.

Frames. Every joint j has a global rotation G[j] (3x3, acting on column vectors); its children sit at
    p[c] = p[j] + G[j] @ rest_offsets[c].
- a joint with several children (pelvis, spine3) takes the frame of two vectors between its
  joints, `Rig.frames` = (j, a_from, a_to, b_from, b_to): e1 along a, e2 along b without its e1
  part, e3 = e1 x e2; G[j] = F(observed) F(rest)^T;
- a joint with one child takes its parent's rotation turned by the smallest rotation (the swing)
  that points its bone the observed way (its twist is its parent's);
- a leaf (wrists, toes, head) has its parent's frame.
Rest pose: faces +z, its left is +x, y up; legs and arms hang down, the head above the neck, the
feet forward, and the children of the pelvis and of spine3 at their mean directions over the
built-in corpus (`fit_rest_directions`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton import T2M, Skeleton

TINY = 1e-12


# --- 3-vectors and 3x3 matrices, written out (..., 3) and (..., 3, 3) ---------------------------

def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _norm(a):
    return np.sqrt(_dot(a, a))


def _unit(a, fallback):
    """a / |a|, or `fallback` (broadcastable) where |a| < TINY."""
    n = _norm(a)[..., None]
    return np.where(n > TINY, a / np.where(n > TINY, n, 1.0), fallback)


def _matvec(R, v):
    return np.stack([R[..., i, 0] * v[..., 0] + R[..., i, 1] * v[..., 1] + R[..., i, 2] * v[..., 2]
                     for i in range(3)], axis=-1)


def _matmul(A, B):
    return np.stack([np.stack([A[..., i, 0] * B[..., 0, k] + A[..., i, 1] * B[..., 1, k] + A[..., i, 2] * B[..., 2, k]
                               for k in range(3)], axis=-1) for i in range(3)], axis=-2)


def _transpose(A):
    return np.swapaxes(A, -1, -2)


def _frame(a, b):
    """(..., 3) x 2 -> (..., 3, 3) rotation whose columns are e1 = a/|a|, e2 = the unit part of b
    orthogonal to e1, e3 = e1 x e2."""
    e1 = _unit(a, np.array([1.0, 0.0, 0.0]))
    e2 = _unit(b - _dot(b, e1)[..., None] * e1, _perpendicular(e1))
    return np.stack([e1, e2, _cross(e1, e2)], axis=-1)


def _perpendicular(u):
    """A unit vector perpendicular to unit u (..., 3): u x x, or u x y where u is near x."""
    x = np.broadcast_to(np.array([1.0, 0.0, 0.0]), u.shape)
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), u.shape)
    near_x = (np.abs(u[..., 0]) > 0.9)[..., None]
    p = _cross(u, np.where(near_x, y, x))
    return p / _norm(p)[..., None]


def _swing(u, v):
    """The smallest rotations (..., 3, 3) turning unit u into unit v (..., 3) (Rodrigues without
    angles: I + [w]x + [w]x^2 / (1 + c), w = u x v, c = u . v); half a turn about a perpendicular
    axis where v = -u."""
    w = _cross(u, v)
    c = _dot(u, v)
    opposite = 1.0 + c < 1e-9
    k = 1.0 / np.where(opposite, 1.0, 1.0 + c)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    one = np.ones_like(c)
    zero = np.zeros_like(c)
    K = np.stack([np.stack([zero, -wz, wy], -1), np.stack([wz, zero, -wx], -1),
                  np.stack([-wy, wx, zero], -1)], -2)  # (..., 3, 3) [w]x
    K2 = _matmul(K, K)
    eye = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, one, zero], -1),
                    np.stack([zero, zero, one], -1)], -2)
    R = eye + K + K2 * k[..., None, None]
    n = _perpendicular(u)
    half_turn = 2.0 * n[..., :, None] * n[..., None, :] - eye
    return np.where(opposite[..., None, None], half_turn, R)


# --- the rig ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Rig:
    """The rigid skeleton's parameters (the manifest's `skeleton.rig`, docs/contract.md)."""
    rest_offsets: np.ndarray  # (J, 3) m: joint j's offset from its parent in the parent's frame
    frames: tuple[tuple[int, int, int, int, int], ...]  # (joint, a_from, a_to, b_from, b_to)
    legs: tuple[tuple[int, int, int, int], ...]  # (hip, knee, ankle, toe): the joints `lock_feet` moves
    blend_frames: int = 3  # a lock fades in and out over this many frames each side, in x and z
    blend_height_frames: int = 0  # ... and in y (0: the height lets go at once)
    hold_height: float = 0.02  # m: a lock lasts while its joint stays this close to the lock's height
    hold_radius: float = 0.2  # m: ... and this close to it on the floor
    smoothing: tuple[float, ...] = (1.0,)  # temporal kernel on the raw joints (odd length, sum 1)

    def to_dict(self) -> dict:
        return {"rest_offsets": [[float(x) for x in r] for r in self.rest_offsets],
                "frames": [list(map(int, f)) for f in self.frames],
                "legs": [list(map(int, leg)) for leg in self.legs],
                "blend_frames": int(self.blend_frames), "blend_height_frames": int(self.blend_height_frames),
                "hold_height": float(self.hold_height), "hold_radius": float(self.hold_radius),
                "smoothing": [float(w) for w in self.smoothing]}


# Directions (unit, in the parent's rest frame) of the children of the pelvis and of spine3: their
# means over the built-in corpus's train split (`python -m attt2m.motion.rigid --fit data/corpus`).
T2M_FITTED = {
    1: (0.5746, -0.7538, -0.3188), 2: (-0.6412, -0.7068, -0.2989), 3: (0.0384, 0.9993, 0.0),
    12: (-0.0333, 0.9994, 0.0), 13: (0.4995, 0.8550, -0.1394), 14: (-0.5568, 0.8199, -0.1336),
}


def _rest_offsets(skel: Skeleton, directions: dict[int, tuple[float, float, float]]) -> np.ndarray:
    d = np.array(skel.raw_offsets, np.float64)
    for j, v in directions.items():
        d[j] = np.asarray(v) / np.linalg.norm(v)
    return d * np.asarray(skel.bone_lengths, np.float64)[:, None]


# A binomial kernel (sigma = 0.7 frames) on the raw joints before the rigid solve: the decoder's
# frame-to-frame jitter would otherwise become jerk. Its weights are exact binary fractions.
BINOMIAL_3 = (0.25, 0.5, 0.25)

# In the rest pose the head sits above the neck and the shoulders beside the collars (the raw
# offsets point those bones forward and down), the arms hang down.
T2M_REST = {**T2M_FITTED, 15: (0.0, 1.0, 0.0), 16: (1.0, 0.0, 0.0), 17: (-1.0, 0.0, 0.0)}

T2M_RIG = Rig(rest_offsets=_rest_offsets(T2M, T2M_REST),
              frames=((0, 2, 1, 0, 3), (9, 14, 13, 9, 12)),
              legs=((1, 4, 7, 10), (2, 5, 8, 11)), smoothing=BINOMIAL_3)


def rig_for(skel: Skeleton) -> Rig | None:
    """The t2m rig; None for KIT (its released joints are in millimetres and its legs have five
    joints with the contacts on the last two: KIT motions keep `recover_joints` + `ground_feet`)."""
    return T2M_RIG if skel.name == "t2m" else None


def _order(parents) -> list[int]:
    """Joints with every parent before its children."""
    depth = []
    for j in range(len(parents)):
        d, k = 0, j
        while parents[k] >= 0:
            k, d = parents[k], d + 1
        depth.append(d)
    return sorted(range(len(parents)), key=lambda j: (depth[j], j))


def _rest_position(rig: Rig, parents, j: int, x: int) -> np.ndarray:
    """Rest position of joint x (j itself or a child of j) relative to j."""
    if x == j:
        return np.zeros(3)
    assert parents[x] == j, (j, x)
    return rig.rest_offsets[x]


def joint_rotations(joints, rig: Rig, parents) -> np.ndarray:
    """joints (T, J, 3) -> global rotations G (T, J, 3, 3) float64 (see the module docstring)."""
    P = np.asarray(joints, np.float64)
    T, J, _ = P.shape
    children = [[c for c in range(J) if parents[c] == j] for j in range(J)]
    frames = {f[0]: f[1:] for f in rig.frames}
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    G = np.zeros((T, J, 3, 3))
    for j in _order(parents):
        ref = G[:, parents[j]] if parents[j] >= 0 else eye
        if j in frames:
            af, at, bf, bt = frames[j]
            rest = _frame(_rest_position(rig, parents, j, at) - _rest_position(rig, parents, j, af),
                          _rest_position(rig, parents, j, bt) - _rest_position(rig, parents, j, bf))
            obs = _frame(P[:, at] - P[:, af], P[:, bt] - P[:, bf])
            G[:, j] = _matmul(obs, np.broadcast_to(_transpose(rest), (T, 3, 3)))
        elif len(children[j]) == 1:
            c = children[j][0]
            u = _unit(_matvec(ref, np.broadcast_to(rig.rest_offsets[c], (T, 3))), np.array([0.0, 1.0, 0.0]))
            v = _unit(P[:, c] - P[:, j], u)
            G[:, j] = _matmul(_swing(u, v), ref)
        elif not children[j]:
            G[:, j] = ref
        else:
            raise ValueError(f"rig: joint {j} has {len(children[j])} children and no frame in rig.frames")
    return G


def forward_kinematics(G, root, rig: Rig, parents) -> np.ndarray:
    """Global rotations (T, J, 3, 3), root positions (T, 3) -> joints (T, J, 3) float64."""
    T, J = G.shape[:2]
    P = np.zeros((T, J, 3))
    P[:, 0] = root
    for c in _order(parents)[1:]:
        p = parents[c]
        P[:, c] = P[:, p] + _matvec(G[:, p], np.broadcast_to(rig.rest_offsets[c], (T, 3)))
    return P


def smooth(joints, kernel) -> np.ndarray:
    """(T, ...) -> (T, ...) float64: sum_k kernel[k] x[t + k - r], frames clamped to the clip."""
    x = np.asarray(joints, np.float64)
    r = len(kernel) // 2
    if len(kernel) == 1 and kernel[0] == 1.0:
        return x.copy()
    idx = np.arange(len(x))
    out = np.zeros_like(x)
    for k, w in enumerate(kernel):
        out = out + w * x[np.clip(idx + k - r, 0, len(x) - 1)]
    return out


def rigid_joints(joints, rig: Rig, parents) -> np.ndarray:
    """joints (T, J, 3) -> (T, J, 3) float64 with the rig's bone lengths: each joint's rotation
    solved from the positions, then forward kinematics from the root."""
    P = np.asarray(joints, np.float64)
    return forward_kinematics(joint_rotations(P, rig, parents), P[:, 0], rig, parents)


# --- foot locking ----------------------------------------------------------------------------------

def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(T,) bool -> [(start, stop)] of its runs of True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _smoothstep_weight(d: np.ndarray, blend: int) -> np.ndarray:
    """Frames d outside a run (0 inside) -> 1 inside, a smoothstep down to 0 over `blend` frames."""
    x = 1.0 - d / (blend + 1.0)
    return np.where(d <= blend, x * x * (3.0 - 2.0 * x), 0.0)


def lock_targets(P: np.ndarray, down: np.ndarray, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """One joint's positions (T, 3) and contact mask (T,) -> (lock position (T, 3), weight (T, 3)).

    Each run of contact frames is held at its mean position. In x and z the run grows over the
    neighbouring frames where the joint stays below its lock's height + `rig.hold_height` and within
    `rig.hold_radius` of it on the floor (the channel let go early, the foot has not left yet).
    Around a run the lock fades out over `rig.blend_frames` frames in x and z and over
    `rig.blend_height_frames` in y (smoothstep weights), so a released foot lifts first and swings
    back onto its own path in the air. Where two runs reach one frame, the one with the larger
    weight wins (a tie: the earlier)."""
    T = len(P)
    target = P.copy()
    weight = np.zeros((T, 3))
    t = np.arange(T)
    for s, e in _runs(down):
        mean = np.cumsum(P[s:e], axis=0)[-1] / (e - s)
        hold = mean[1] + rig.hold_height
        r2 = rig.hold_radius * rig.hold_radius

        def near(k):
            dx, dz = P[k, 0] - mean[0], P[k, 2] - mean[2]
            return P[k, 1] < hold and dx * dx + dz * dz < r2

        s_xz, e_xz = s, e
        while s_xz > 0 and not down[s_xz - 1] and near(s_xz - 1):
            s_xz -= 1
        while e_xz < T and not down[e_xz] and near(e_xz):
            e_xz += 1
        d = np.maximum(np.maximum(s - t, t - (e - 1)), 0)  # (T,) frames outside the run
        d_xz = np.maximum(np.maximum(s_xz - t, t - (e_xz - 1)), 0)  # ... outside the grown run
        w_xz = _smoothstep_weight(d_xz, rig.blend_frames)
        w_y = _smoothstep_weight(d, rig.blend_height_frames)
        better = w_xz + w_y > weight[:, 0] + weight[:, 1]
        target[better] = mean
        weight[better] = np.stack([w_xz, w_y, w_xz], axis=-1)[better]
    return target, weight


def two_bone_ik(H, K, A, target, l1: float, l2: float):
    """Hip, knee, ankle (T, 3) and the ankle's target (T, 3) -> (knee, ankle) (T, 3) with |knee - hip|
    = l1, |ankle - knee| = l2, the ankle at the target or as near as the leg reaches, the knee in
    the plane of the hip, the target and the old knee."""
    d_vec = target - H
    d = _norm(d_vec)
    u = _unit(d_vec, _unit(A - H, np.array([0.0, -1.0, 0.0])))
    dc = np.minimum(np.maximum(d, abs(l1 - l2) + 1e-6), (l1 + l2) * (1.0 - 1e-6))
    a = (l1 * l1 - l2 * l2 + dc * dc) / (2.0 * dc)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    q = K - H
    pole = _unit(q - _dot(q, u)[..., None] * u, _perpendicular(u))
    knee = H + a[..., None] * u + h[..., None] * pole
    return knee, H + dc[..., None] * u


def _above(F, A, length: float, lo):
    """Toe positions F (T, 3) at `length` from the ankles A, raised to height lo (T,) where they
    are below it: the same heading on the floor, the horizontal reach shortened."""
    dy = lo - A[:, 1]
    reach = np.sqrt(np.maximum(length * length - dy * dy, 0.0))
    hx, hz = F[:, 0] - A[:, 0], F[:, 2] - A[:, 2]
    n = np.sqrt(hx * hx + hz * hz)
    ok = n > TINY
    n = np.where(ok, n, 1.0)
    lifted = np.stack([A[:, 0] + reach * np.where(ok, hx / n, 0.0), lo,
                       A[:, 2] + reach * np.where(ok, hz / n, 1.0)], axis=-1)
    return np.where((F[:, 1] < lo)[:, None], lifted, F)


def lock_feet(joints, features, rig: Rig, skel: Skeleton) -> np.ndarray:
    """Rigid, grounded joints (T, J, 3) and their decoded features (T, D) -> joints (T, J, 3) float64
    whose ankles and toes hold still while down. A foot joint is down where `ground_feet` counts it
    grounded (contact channel above `skel.ground_contact`, within `skel.ground_gate` of the floor).
    The ankle's target is its lock blended with where it was; the leg (hip fixed) reaches it by IK;
    the toe keeps the foot's direction unless it is down itself, then it points at its lock, and it
    does not go below the floor (y = 0) unless it was there before."""
    P = np.asarray(joints, np.float64).copy()
    f = np.asarray(features, np.float64)
    if not rig.legs or len(P) == 0:
        return P
    from .features import grounded_mask

    feet = list(skel.feet_left) + list(skel.feet_right)
    down = grounded_mask(P, f, skel)  # (T, 4)
    for hip, knee, ankle, toe in rig.legs:
        a_tgt, a_w = lock_targets(P[:, ankle], down[:, feet.index(ankle)], rig)  # (T, 3) each
        t_tgt, t_w = lock_targets(P[:, toe], down[:, feet.index(toe)], rig)
        moved = (a_w[:, 0] > 0) | (a_w[:, 1] > 0) | (t_w[:, 0] > 0) | (t_w[:, 1] > 0)
        if not moved.any():
            continue
        A0, F0 = P[:, ankle], P[:, toe]
        l1, l2, l3 = (float(_norm(rig.rest_offsets[j])) for j in (knee, ankle, toe))
        target = A0 + a_w * (a_tgt - A0)
        # a toe that is down holds the ankle on the sphere of the foot's length around it
        on_toe = t_tgt + l3 * _unit(target - t_tgt, _unit(A0 - F0, np.array([0.0, 0.0, -1.0])))
        target = target + t_w * (on_toe - target)
        K, A = two_bone_ik(P[:, hip], P[:, knee], A0, target, l1, l2)
        free = F0 + (A - A0)
        toe_to = free + t_w * (t_tgt - free)
        F = A + l3 * _unit(toe_to - A, _unit(F0 - A0, np.array([0.0, 0.0, 1.0])))
        F = _above(F, A, l3, np.minimum(F0[:, 1], 0.0))
        m = moved[:, None]
        P[:, knee] = np.where(m, K, P[:, knee])
        P[:, ankle] = np.where(m, A, A0)
        P[:, toe] = np.where(m, F, F0)
    return P


# --- fitting the rest directions --------------------------------------------------------------------

def fit_rest_directions(joint_clips, rig: Rig, parents) -> dict[int, np.ndarray]:
    """Clips of joints (T, J, 3) -> {child: unit mean direction in its parent's observed frame} for the
    children of the joints in `rig.frames`."""
    sums: dict[int, np.ndarray] = {}
    for P in joint_clips:
        P = np.asarray(P, np.float64)
        for j, af, at, bf, bt in rig.frames:
            F = _frame(P[:, at] - P[:, af], P[:, bt] - P[:, bf])  # (T, 3, 3)
            for c in [c for c in range(len(parents)) if parents[c] == j]:
                d = _unit(P[:, c] - P[:, j], np.zeros(3))
                local = _matvec(_transpose(F), d)
                sums[c] = sums.get(c, 0) + local.sum(0)
    return {c: s / np.linalg.norm(s) for c, s in sums.items()}


def main(argv=None) -> int:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description="fit the rig's rest directions on a corpus's train joints")
    ap.add_argument("--fit", required=True, help="dataset folder with new_joints/ and train.txt")
    ap.add_argument("--limit", type=int, default=0)
    a = ap.parse_args(argv)
    root = Path(a.fit)
    names = [n.strip() for n in open(root / "train.txt") if n.strip()]
    names = names[:a.limit] if a.limit else names
    clips = (np.load(root / "new_joints" / f"{n}.npy") for n in names)
    fitted = fit_rest_directions(clips, T2M_RIG, T2M.parents)
    for c, d in sorted(fitted.items()):
        print(f"    {c}: ({d[0]:.4f}, {d[1]:.4f}, {d[2]:.4f}),  # {T2M.joint_names[c]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
