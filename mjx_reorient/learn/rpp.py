"""The Reorientation Pose Planner's Q-network (Flax), after the Point Cloud Transformer (PCT).

Two parts, as in the paper (Sec. IV-B) and PCT (Guo et al. 2021):

* **Neighbor Embedding (NE)**, per scene cloud (P, 4): two point-wise linear layers, then two
  sample-and-group stages. A stage takes ``S`` centres, groups each centre's ``k`` nearest points
  (by position), maps ``[f_neighbour - f_centre, f_centre]`` through a shared two-layer MLP and
  max-pools over the group. The centres are the first ``S`` points of the cloud: the clouds come
  in farthest-point order (:func:`mjx_reorient.learn.features.fps_order`), so taking a prefix *is*
  farthest point sampling. Sampling and the kNN grouping depend on positions only, not on the
  weights, so they are computed once in numpy (:func:`mjx_reorient.learn.features.group_indices`)
  and passed in as index arrays: identical in the Flax and numpy forwards, and no ``top_k``
  in the jitted graph (it dominated the step time on CPU). Output: (S2, D) features per cloud.
* **Point Cloud Evaluation Net (PCEN)**, per candidate: each of the candidate's S2 features is
  concatenated with the max-pooled features of the start cloud and of the goal cloud (3D), mapped
  to D, passed through ``n_attention`` stacked offset-attention modules (PCT's: the attention
  output is subtracted from the input, mapped by linear + LayerNorm + ReLU and added back), the
  modules' outputs concatenated and fused by a 1x1 convolution (a point-wise linear layer), pooled
  (max and mean over points), then two linear layers give one Q-value.

PCT's batch norms are LayerNorms here: a DQN's batches are small and correlated and the numpy
forward then needs no running statistics.

The start and goal clouds are encoded once per problem (:func:`q_values` encodes the start cloud
and the K candidate clouds, the goal's being the last, in one NE call), not once per candidate.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_reorient.learn.config import RPPConfig

__all__ = ["RPPNet", "network_config", "init_params", "encode", "evaluate", "q_values", "q_batch"]


def network_config(cfg: RPPConfig) -> dict:
    """JSON-able description of the network (written beside checkpoints and in the export)."""
    return {
        "kind": "rpp_pct",
        "n_points": int(cfg.n_points),
        "n_object": int(cfg.n_points) // 2,
        "window": 0.2,
        "point_dim": 4,
        "k_neighbors": int(cfg.k_neighbors),
        "n_groups": [int(s) for s in cfg.n_groups],
        "embed_dim": int(cfg.embed_dim),
        "heads": int(cfg.heads),
        "n_attention": int(cfg.n_attention),
        "fuse_dim": int(cfg.fuse_dim),
        "mlp_hidden": int(cfg.mlp_hidden),
    }


class _SampleGroup(nn.Module):
    dim: int

    @nn.compact
    def __call__(self, feat, idx):
        """feat (B, N, C), idx (B, S, k) neighbour rows of the S centres (the first S points)
        -> (B, S, dim)."""
        s = idx.shape[1]
        grouped = jax.vmap(lambda f, i: f[i])(feat, idx)  # (B, S, k, C)
        centre = jnp.broadcast_to(feat[:, :s, None, :], grouped.shape)
        h = jnp.concatenate([grouped - centre, centre], axis=-1)
        h = nn.relu(nn.LayerNorm(name="ln0")(nn.Dense(self.dim, name="fc0")(h)))
        h = nn.relu(nn.LayerNorm(name="ln1")(nn.Dense(self.dim, name="fc1")(h)))
        return jnp.max(h, axis=2)


class _OffsetAttention(nn.Module):
    dim: int
    heads: int

    @nn.compact
    def __call__(self, x):
        """x (B, S, D) -> (B, S, D)."""
        b, s, d = x.shape
        dq = max(d // (4 * self.heads), 1)
        # PCT shares the query and key projections.
        qk = nn.Dense(dq * self.heads, use_bias=False, name="qk")(x).reshape(b, s, self.heads, dq)
        v = nn.Dense(d, name="v")(x).reshape(b, s, self.heads, d // self.heads)
        energy = jnp.einsum("bihc,bjhc->bhij", qk, qk) / jnp.sqrt(dq)
        attn = jax.nn.softmax(energy, axis=-1)
        attn = attn / (1e-9 + jnp.sum(attn, axis=-2, keepdims=True))  # PCT's column l1 norm
        out = jnp.einsum("bhij,bihc->bjhc", attn, v).reshape(b, s, d)
        off = nn.relu(nn.LayerNorm(name="ln")(nn.Dense(d, name="trans")(x - out)))
        return x + off


class RPPNet(nn.Module):
    """The Q-network; call :meth:`encode` and :meth:`evaluate` through ``apply(..., method=)``."""

    cfg: RPPConfig

    def setup(self):
        c = self.cfg
        d = c.embed_dim
        self.pw0 = nn.Dense(d // 2)
        self.pw_ln0 = nn.LayerNorm()
        self.pw1 = nn.Dense(d // 2)
        self.pw_ln1 = nn.LayerNorm()
        self.sg = [_SampleGroup(d, name=f"sg{i}") for i in range(len(c.n_groups))]
        self.inp = nn.Dense(d)
        self.att = [_OffsetAttention(d, int(c.heads), name=f"att{i}") for i in range(c.n_attention)]
        self.fuse = nn.Dense(c.fuse_dim)
        self.fuse_ln = nn.LayerNorm()
        self.fc0 = nn.Dense(c.mlp_hidden)
        self.fc1 = nn.Dense(1)

    def encode(self, clouds, groups):
        """NE: clouds (B, P, 4) in farthest-point order and their neighbour indices
        ``groups`` (one (B, S_i, k) int array per stage) -> features (B, S2, D)."""
        h = nn.relu(self.pw_ln0(self.pw0(clouds)))
        h = nn.relu(self.pw_ln1(self.pw1(h)))
        for sg, idx in zip(self.sg, groups, strict=True):
            h = sg(h, idx)
        return h

    def evaluate(self, f_cand, f_init, f_goal):
        """PCEN: f_cand (N, S, D), f_init and f_goal (N, S, D) or (S, D) -> Q (N,)."""
        n, s, _ = f_cand.shape
        g_init = jnp.broadcast_to(jnp.max(f_init, axis=-2), (n, f_cand.shape[-1]))
        g_goal = jnp.broadcast_to(jnp.max(f_goal, axis=-2), (n, f_cand.shape[-1]))
        ctx = jnp.concatenate([g_init, g_goal], axis=-1)[:, None, :]
        x = jnp.concatenate([f_cand, jnp.broadcast_to(ctx, (n, s, ctx.shape[-1]))], axis=-1)
        x = nn.relu(self.inp(x))
        outs = []
        for a in self.att:
            x = a(x)
            outs.append(x)
        x = nn.relu(self.fuse_ln(self.fuse(jnp.concatenate(outs, axis=-1))))
        g = jnp.concatenate([jnp.max(x, axis=1), jnp.mean(x, axis=1)], axis=-1)
        return self.fc1(nn.relu(self.fc0(g)))[:, 0]

    def __call__(self, clouds, groups):
        """Q-values (K,) of one problem: clouds (1 + K, P, 4), the start cloud first and the goal's
        last, with their ``groups``."""
        f = self.encode(clouds, groups)
        return self.evaluate(f[1:], f[0], f[-1])


def init_params(cfg: RPPConfig, key: jax.Array):
    """Initial parameters (a pytree) of :class:`RPPNet` for ``cfg``."""
    clouds = jnp.zeros((3, cfg.n_points, 4), jnp.float32)
    groups = tuple(jnp.zeros((3, int(s), cfg.k_neighbors), jnp.int32) for s in cfg.n_groups)
    return RPPNet(cfg).init(key, clouds, groups)


def encode(cfg: RPPConfig, params, clouds, groups):
    """NE features (B, S2, D) of clouds (B, P, 4) with their neighbour indices."""
    return RPPNet(cfg).apply(params, clouds, groups, method=RPPNet.encode)


def evaluate(cfg: RPPConfig, params, f_cand, f_init, f_goal):
    """PCEN Q-values (N,) from NE features (see :meth:`RPPNet.evaluate`)."""
    return RPPNet(cfg).apply(params, f_cand, f_init, f_goal, method=RPPNet.evaluate)


def q_values(cfg: RPPConfig, params, clouds, groups):
    """Q-values (K,) of one problem's candidates: ``clouds`` (1 + K, P, 4) the start cloud first
    and the goal's last (one NE call for all of them)."""
    return RPPNet(cfg).apply(params, clouds, groups)


def q_batch(cfg: RPPConfig, params, clouds, groups):
    """Q-values (B,) of B (problem, candidate) pairs: ``clouds`` (3, B, P, 4) are the start,
    candidate and goal clouds of each pair, ``groups`` their indices, each (3, B, S_i, k). The
    DQN update's forward: one NE call over the 3B clouds."""
    b = clouds.shape[1]
    flat = clouds.reshape((3 * b,) + clouds.shape[2:])
    f = encode(cfg, params, flat, tuple(g.reshape((3 * b,) + g.shape[2:]) for g in groups))
    return evaluate(cfg, params, f[b : 2 * b], f[:b], f[2 * b :])
