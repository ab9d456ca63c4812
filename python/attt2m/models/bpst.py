"""BPST: the Body-Part attention-based Spatio-Temporal encoder's spatial half (paper Sec. 3.2).

Each frame's feature vector (263 dims for t2m, 251 for KIT) is cut into n + 1 motion tokens
x_i = {j_root, j_1, ..., j_{n-1}, c_f}:
- j_root (7): root angular velocity, root linear velocity xz, root height, the root's local velocity;
- j_k (12) for k = 1..n-1: ric position (3), rot6d (6), local velocity (3) of joint k;
- c_f (4): the foot contacts.
Eq. 1: a separate linear map per token type I = {root, others, contact} to the same width.
Eq. 2: multi-head self-attention over the n + 1 tokens of a frame with an additive body-part mask
M (0 where tokens i and j share a body part, -inf otherwise), then an FFN. The five parts come
from `attt2m.motion.skeleton` (torso, left/right arm, left/right leg); the contact token belongs to
both legs. Output f_s: the n + 1 token features of each frame, flattened for the temporal encoder.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


def token_layout(n_joints: int, feature_dim: int):
    """Index lists cutting a HumanML3D-style vector into root / joint / contact tokens."""
    J = n_joints
    ric, rot, vel = 4, 4 + 3 * (J - 1), 4 + 9 * (J - 1)
    expected = 4 + 9 * (J - 1) + 3 * J + 4
    if feature_dim != expected:
        raise ValueError(f"feature_dim {feature_dim} does not fit {J} joints (HumanML3D layout needs {expected})")
    root = [0, 1, 2, 3] + [vel, vel + 1, vel + 2]                                  # 7
    joints = [[ric + 3 * (k - 1) + c for c in range(3)] + [rot + 6 * (k - 1) + c for c in range(6)]
              + [vel + 3 * k + c for c in range(3)] for k in range(1, J)]         # (J-1, 12)
    contact = list(range(feature_dim - 4, feature_dim))                            # 4
    return root, joints, contact


def body_parts(skel) -> list[list[int]]:
    """The skeleton's five parts (torso, left/right arm, left/right leg) as token indices
    (0 = root, k = joint k, n_joints = the contact token, which attt2m.motion.skeleton puts in both legs)."""
    parts = [list(p) for p in skel.body_parts.values()]
    if len(parts) != 5:
        raise ValueError(f"skeleton {skel.name}: expected 5 body parts, got {list(skel.body_parts)}")
    return parts


def body_part_mask(parts: list[list[int]], n_tokens: int) -> torch.Tensor:
    """M (n+1, n+1): 0 where two tokens share a part, -inf elsewhere (every token is in some part)."""
    same = torch.zeros(n_tokens, n_tokens, dtype=torch.bool)
    for p in parts:
        idx = torch.tensor(p)
        same[idx.unsqueeze(1), idx.unsqueeze(0)] = True
    missing = (~same.any(1)).nonzero().flatten().tolist()
    if missing:
        raise ValueError(f"tokens {missing} belong to no body part")
    return torch.zeros(n_tokens, n_tokens).masked_fill(~same, float("-inf"))


class BodyPartAttention(nn.Module):
    """Eq. 2 with H heads: softmax((Q K^T + M) / sqrt(D)) V, then an FFN (pre-norm residuals)."""

    def __init__(self, width: int, n_head: int, ffn: int, dropout: float):
        super().__init__()
        self.n_head = n_head
        self.ln1, self.ln2 = nn.LayerNorm(width), nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.ffn = nn.Sequential(nn.Linear(width, ffn), nn.GELU(), nn.Linear(ffn, width), nn.Dropout(dropout))
        self.dropout = dropout

    def forward(self, x, mask):                                   # x (N, S, W), mask (S, S)
        N, S, W = x.shape
        q, k, v = self.qkv(self.ln1(x)).view(N, S, 3, self.n_head, W // self.n_head).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask,
                                           dropout_p=self.dropout if self.training else 0.0)  # (N, H, S, Dh)
        x = x + self.proj(a.transpose(1, 2).reshape(N, S, W))
        return x + self.ffn(self.ln2(x))


class BPST(nn.Module):
    """x (B, T, D) -> f_s (B, T, (n+1) * width)."""

    def __init__(self, skel, width: int, n_layer: int, n_head: int, ffn: int, dropout: float):
        super().__init__()
        root, joints, contact = token_layout(skel.n_joints, skel.feature_dim)
        self.register_buffer("root_idx", torch.tensor(root), persistent=False)
        self.register_buffer("joint_idx", torch.tensor(joints), persistent=False)
        self.register_buffer("contact_idx", torch.tensor(contact), persistent=False)
        self.n_tokens = skel.n_joints + 1
        self.register_buffer("M", body_part_mask(body_parts(skel), self.n_tokens), persistent=False)
        # Eq. 1: one linear map per token type
        self.W_root = nn.Linear(len(root), width)
        self.W_others = nn.Linear(len(joints[0]), width)
        self.W_contact = nn.Linear(len(contact), width)
        self.token_emb = nn.Parameter(torch.zeros(self.n_tokens, width))       # which token (joint identity)
        nn.init.normal_(self.token_emb, std=0.02)
        self.layers = nn.ModuleList([BodyPartAttention(width, n_head, ffn, dropout) for _ in range(n_layer)])
        self.ln = nn.LayerNorm(width)
        self.out_dim = self.n_tokens * width

    def tokens(self, x):                                            # x (B, T, D)
        j_root = self.W_root(x[..., self.root_idx]).unsqueeze(-2)    # (B, T, 1, W)
        j_k = self.W_others(x[..., self.joint_idx])                  # (B, T, n-1, W)
        c_f = self.W_contact(x[..., self.contact_idx]).unsqueeze(-2) # (B, T, 1, W)
        return torch.cat([j_root, j_k, c_f], dim=-2) + self.token_emb  # (B, T, n+1, W)

    def forward(self, x):                                           # x (B, T, D)
        B, T, _ = x.shape
        h = self.tokens(x).flatten(0, 1)                            # (B*T, n+1, W)
        for layer in self.layers:
            h = layer(h, self.M)
        return self.ln(h).reshape(B, T, -1)                         # (B, T, (n+1) W)
