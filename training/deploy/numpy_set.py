"""Torch-free deployment of the set policy (:class:`training.set_policy.SetPolicy`) behind ``act(obs)``.

The same computation as the torch module, in numpy: the context entries and the per-slot features of every
obstacle slot (relative centre, radius, presence, clearance to the payload segment, closest-point parameter,
unit vector), normalised; one shared encoder over the slots; masked max- and mean-pooling; the head; the radial
squash. Like the torch module it takes an observation with any number of obstacle slots K.

It is arranged for speed (``scripts/bench_policy.py`` measures it; the parity tests in
``tests/training/test_set_policy.py`` compare every path with torch):

* The normalisation is folded into the weights at construction (a scale per input; the means are still
  subtracted from the inputs, so that no large constant cancels in float32), with the presence flag of a present
  slot (1) and the biases. The encoder's and the head's first layers are split into slot, pooled and context
  columns, so the context part is computed once per observation, not once per slot.
* Only present slots go through the encoder. A presence flag is 0 or 1 in every observation of the env; for
  other values both entry points fall back to the literal masked computation of the torch module
  (:meth:`NumpySetPolicy._act_masked`), so that they match it for any input.
* :meth:`~NumpySetPolicy.act` (one observation) computes the slot geometry in plain Python floats and the
  layers with a few small float32 products into preallocated buffers: there numpy's per-call overhead, not the
  arithmetic, is the cost, so the number of numpy calls is what is kept small.
* :meth:`~NumpySetPolicy.act_batch` works feature-major (one row per feature, one column per observation), in
  chunks of :data:`CHUNK` observations and in buffers reused across calls (fresh arrays of a few MB cost page
  faults on every call). It sorts the observations by their number of present slots, so that those having a
  j-th present slot come first: the embeddings of the j-th present slots are one block, pooled with whole-block
  ``maximum``/``add`` (no masks, ``where`` or fancy indexing of embeddings); the head's first product skips the
  pooled rows for the observations without obstacles and takes one set of them (max- and mean-pool coincide)
  for those with one. The head's two 128-wide products are most of the remaining time.

The export (written by :func:`training.deploy.numpy.export_numpy`, with its content hash) is a pickle-free
``.npz``: the encoder and head layers, the normalisation statistics, the context indices, and a JSON header
(format, activation, the training observation size, the obstacle margin, the policy's metadata).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hrc_env.networks import ACTIVATIONS
from hrc_env.observation import N_FIXED, OBSTACLE_FIELDS
from training.deploy.base import DeployedPolicy, export_meta, squash

FORMAT = "hrc-set-policy-npz-v1"

Layers = list[tuple[np.ndarray, np.ndarray]]

SLOT_FEATURES = 8
"""Per-slot features of the torch module: centre x, y, radius, presence, clearance, t, unit vector x, y."""
COMPUTED = (0, 1, 2, 4, 5, 6, 7)
"""The slot features computed for a present slot (its presence flag, 1, is folded into the bias)."""
CHUNK = 2048
"""Observations per chunk of :meth:`NumpySetPolicy.act_batch` (bounds its buffers at a few MB)."""
_MIN_DISTANCE = math.sqrt(1e-12)
"""The torch module clamps the squared distance of a centre to the payload at 1e-12."""


def _tanh(h: np.ndarray) -> np.ndarray:
    return np.tanh(h, out=h)


def _relu(h: np.ndarray) -> np.ndarray:
    return np.maximum(h, 0.0, out=h)


def _elu(h: np.ndarray) -> np.ndarray:
    np.copyto(h, np.expm1(h), where=h < 0)
    return h


def _silu(h: np.ndarray) -> np.ndarray:
    h /= 1.0 + np.exp(-h)
    return h


IN_PLACE: dict[str, Callable[[np.ndarray], np.ndarray]] = {"tanh": _tanh, "relu": _relu, "elu": _elu, "silu": _silu}
"""The activations of :data:`hrc_env.networks.ACTIVATIONS`, in place (they return their argument; named
functions, so that a policy pickles)."""


@dataclass(frozen=True)
class _Layout:
    """What depends on the observation size ``16 + 4K``: K, the context entries, the weights and buffer of ``act``.

    The input vector of ``act`` is ``[max-pool | mean-pool | centred observation | 1]``.
    """

    slots: int
    """K."""
    runs: tuple[tuple[int, int, int], ...]
    """The context entries as runs of consecutive observation entries ``(first, stop, position in the context)``."""
    ctx_mean: np.ndarray
    """``(16 + 4K,)``: the context means at the context entries, 0 elsewhere."""
    inputs: np.ndarray
    """Buffer ``(2W + 16 + 4K + 1,)``: the input vector of ``act`` (its last entry is 1)."""
    views: tuple[np.ndarray, ...]
    """Views of ``inputs``, made once (not a new view object per call): max-pool, mean-pool, centred observation,
    ``[centred observation | 1]``, ``[mean-pool | centred observation | 1]``."""
    encoder: np.ndarray
    """``(16 + 4K + 1, W0)``: the encoder's first layer on ``[centred observation | 1]`` (context and bias).

    The matrices of ``act`` are stored ``(in, out)``: a vector times a matrix is the faster BLAS product here.
    """
    head_any: np.ndarray
    """``(2W + 16 + 4K + 1, H)``: the head's first layer on the whole input vector, with obstacles."""
    head_one: np.ndarray
    """``(W + 16 + 4K + 1, H)``: the same for one present slot, on ``[embedding | centred observation | 1]``."""
    head_none: np.ndarray
    """``(16 + 4K + 1, H)``: the same without obstacles, on ``[centred observation | 1]``."""


class NumpySetPolicy(DeployedPolicy):
    """``act(obs)`` of a set policy in numpy (float32 arithmetic).

    ``act`` and ``act_batch`` reuse buffers: one instance serves one thread at a time.

    Args:
        encoder: ``(W, b)`` layers of the per-slot encoder (its first layer takes 8 slot features, then the
            context); an activation follows every layer.
        head: ``(W, b)`` layers of the head (its input: context, max-pool, mean-pool, any-obstacle flag); an
            activation follows every layer but the last, which has 2 outputs.
        activation: A name in :data:`hrc_env.networks.ACTIVATIONS`.
        stats: ``index`` (context indices for the training observation size), ``ctx_mean``, ``ctx_std``,
            ``slot_mean``, ``slot_std``.
        obs_dim: The training observation size (other sizes ``16 + 4K`` are accepted too).
        margin: The obstacle margin δ [m] added to every present radius.
        meta: The policy's metadata.
    """

    def __init__(
        self,
        encoder: Layers,
        head: Layers,
        activation: str,
        stats: dict[str, np.ndarray],
        obs_dim: int,
        margin: float = 0.0,
        meta: dict[str, Any] | None = None,
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        f32 = np.float32
        self.encoder = [(np.ascontiguousarray(w, f32), np.ascontiguousarray(b, f32)) for w, b in encoder]
        self.head = [(np.ascontiguousarray(w, f32), np.ascontiguousarray(b, f32)) for w, b in head]
        self.activation, self._activate = activation, IN_PLACE[activation]
        self.stats = {k: np.asarray(v) for k, v in stats.items()}
        self.trained_dim, self.margin = int(obs_dim), float(margin)
        n_context = len(self.stats["index"])
        first = self.encoder[0][0]
        if first.shape[1] != SLOT_FEATURES + n_context or self.head[-1][0].shape[0] != 2:
            raise ValueError(
                f"layers: the encoder must take 8 + {n_context} inputs and the head give 2 outputs, got "
                f"{first.shape[1]} and {self.head[-1][0].shape[0]}"
            )
        width = self.encoder[-1][0].shape[0]
        if self.head[0][0].shape[1] != n_context + 2 * width + 1:
            raise ValueError(
                f"layers: the head must take {n_context} + 2·{width} + 1 inputs, got {self.head[0][0].shape[1]}"
            )
        self._w_slot, self._w_ctx = first[:, :SLOT_FEATURES].copy(), first[:, SLOT_FEATURES:].copy()
        super().__init__(obs_dim, dict(meta or {}, obstacle_margin=self.margin), any_slots=True)
        self._indices: dict[int, np.ndarray] = {}
        self._layouts: dict[int, _Layout] = {}
        self._workspace: dict[str, np.ndarray] = {}
        self._fold()

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # Rebuilt from the constructor's arguments: pickling (or deepcopy) would turn the buffers' views into
        # arrays of their own, no longer sharing memory with the buffers.
        args = (self.encoder, self.head, self.activation, self.stats, self.trained_dim, self.margin, self.meta)
        return type(self), args

    def _fold(self) -> None:
        """The weights of the fast paths, normalisation folded in (computed in float64, stored in float32)."""
        f32, f64 = np.float32, np.float64
        C = self._n_context = len(self.stats["index"])
        ctx_std, slot_std = (np.asarray(self.stats[k], f64) for k in ("ctx_std", "slot_std"))
        self._ctx_mean = np.asarray(self.stats["ctx_mean"], f32)
        self._slot_mean = [float(v) for v in np.asarray(self.stats["slot_mean"], f32)[list(COMPUTED)]]
        w0, b0 = (np.asarray(a, f64) for a in self.encoder[0])
        w_slot = w0[:, :SLOT_FEATURES] / slot_std  # the input (x − μ)/σ is the input x − μ with weights W/σ
        w_ctx = w0[:, SLOT_FEATURES:] / ctx_std
        presence = (1.0 - float(self.stats["slot_mean"][3])) * w_slot[:, 3]  # a present slot's flag: constant
        enc_slot, enc_bias = w_slot[:, list(COMPUTED)], b0 + presence
        W0, W = w0.shape[0], self.encoder[-1][0].shape[0]
        self._width0, self._width = W0, W
        w1, b1 = (np.asarray(a, f64) for a in self.head[0])
        h_ctx, h_best, h_mean, h_any = w1[:, :C] / ctx_std, w1[:, C : C + W], w1[:, C + W : C + 2 * W], w1[:, -1]
        # act_batch, feature-major (a row per feature, a column per observation): encoder input rows [7 slot
        # features | context | 1], head input rows [max-pool | mean-pool | context | 1]; the any-obstacle flag
        # is 1 exactly for the observations whose pooled rows the product takes
        self._enc_batch = np.hstack([enc_slot, w_ctx, enc_bias[:, None]]).astype(f32)
        self._head_any = np.hstack([h_best, h_mean, h_ctx, (b1 + h_any)[:, None]]).astype(f32)
        self._head_none = np.hstack([h_ctx, b1[:, None]]).astype(f32)
        # one obstacle: its max- and mean-pool are its embedding, so rows [mean | context | 1] suffice
        self._head_one = np.hstack([h_best + h_mean, h_ctx, (b1 + h_any)[:, None]]).astype(f32)
        self._ctx_mean_rows = self._ctx_mean[:, None]
        # act: every product takes an input vector ending in 1 and has the bias as its matrix's last row, so
        # that no separate bias addition (a numpy call each) is needed; _layout completes the first layers
        self._one = {"enc_ctx": w_ctx, "enc_bias": enc_bias, "h_ctx": h_ctx, "h_best": h_best, "h_mean": h_mean,
                     "b_any": b1 + h_any, "b_none": b1}  # fmt: skip
        self._slot_weights = np.empty((len(COMPUTED) + 1, W0), f32)  # [slot features | 1] → first layer
        self._slot_weights[:-1] = enc_slot.T
        self._head_out = [np.ones(w.shape[0] + 1, f32) for w, _ in self.head]  # layer outputs, then a 1
        self._head_views = [out[:-1] for out in self._head_out]
        self._head_aug = [np.ascontiguousarray(np.vstack([w.T, b])) for w, b in self.head[1:]]  # (in + 1, out)
        self._mean_weights: dict[int, np.ndarray] = {}

    def _index(self, obs_dim: int) -> np.ndarray:
        if obs_dim not in self._indices:
            index = self.stats["index"]
            shift = obs_dim - self.trained_dim  # α, β and the time left follow the obstacle block
            self._indices[obs_dim] = np.where(index >= self.trained_dim - 3, index + shift, index)
        return self._indices[obs_dim]

    def _layout(self, obs_dim: int) -> _Layout:
        layout = self._layouts.get(obs_dim)
        if layout is None:
            index = [int(i) for i in self._index(obs_dim)]
            runs: list[tuple[int, int, int]] = []
            for position, entry in enumerate(index):
                if runs and runs[-1][1] == entry:
                    runs[-1] = (runs[-1][0], entry + 1, runs[-1][2])
                else:
                    runs.append((entry, entry + 1, position))
            mean = np.zeros(obs_dim, np.float32)
            mean[index] = self._ctx_mean
            one, W = self._one, self._width

            def on_observation(weights: np.ndarray, bias: np.ndarray) -> np.ndarray:
                matrix = np.zeros((weights.shape[0], obs_dim + 1))
                matrix[:, index], matrix[:, -1] = weights, bias
                return matrix

            def vector_times(matrix: np.ndarray) -> np.ndarray:
                return np.ascontiguousarray(matrix.T, np.float32)

            encoder = on_observation(one["enc_ctx"], one["enc_bias"])
            any_ = on_observation(one["h_ctx"], one["b_any"])
            inputs = np.zeros(2 * W + obs_dim + 1, np.float32)
            inputs[-1] = 1.0
            views = (inputs[:W], inputs[W : 2 * W], inputs[2 * W : -1], inputs[2 * W :], inputs[W:])
            layout = _Layout(
                (obs_dim - 16) // OBSTACLE_FIELDS, tuple(runs), mean, inputs, views, vector_times(encoder),
                vector_times(np.hstack([one["h_best"], one["h_mean"], any_])),
                vector_times(np.hstack([one["h_best"] + one["h_mean"], any_])),  # one slot: max = mean
                vector_times(on_observation(one["h_ctx"], one["b_none"])),
            )  # fmt: skip
            self._layouts[obs_dim] = layout
        return layout

    def _buffer(self, name: str, rows: int, columns: int) -> np.ndarray:
        """A C-contiguous float32 ``(rows, columns)`` view of the reused buffer ``name`` (grown on demand)."""
        size = rows * columns
        flat = self._workspace.get(name)
        if flat is None or flat.size < size:
            flat = self._workspace[name] = np.empty(size, np.float32)
        return flat[:size].reshape(rows, columns)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        x = self.check_obs(obs)
        D = x.shape[0]
        layout = self._layouts.get(D) or self._layout(D)
        v = x.tolist()  # the geometry of a few slots is cheaper in Python floats than in numpy calls
        px, py = v[4], v[5]
        pp = px * px + py * py + 1e-9
        margin, (m0, m1, m2, m3, m4, m5, m6) = self.margin, self._slot_mean
        features: list[float] = []  # 8 per present slot: the centred features, then 1
        slots = iter(v[N_FIXED : N_FIXED + OBSTACLE_FIELDS * layout.slots])
        for cx, cy, radius, present in zip(slots, slots, slots, slots, strict=True):
            if present != 1.0:
                if present == 0.0:
                    continue
                return self._act_masked(x[None])[0]
            r = radius + margin
            t = (cx * px + cy * py) / pp
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            ox, oy = cx - t * px, cy - t * py
            d = ox * ox + oy * oy
            d = _MIN_DISTANCE if d < 1e-12 else math.sqrt(d)
            features += (cx - m0, cy - m1, r - m2, d - r - m3, t - m4, ox / d - m5, oy / d - m6, 1.0)
        best, mean, centred, tail, one = layout.views
        np.subtract(x, layout.ctx_mean, out=centred)
        z = self._head_views[0]
        n = len(features) // 8
        if n == 0:
            np.dot(tail, layout.head_none, out=z)
            return self._head_tail()
        # the context part of the encoder's first layer is its weights' last row, for the slots' trailing 1
        weights = self._slot_weights
        np.dot(tail, layout.encoder, out=weights[-1])
        e = self._activate(np.dot(np.array(features, np.float32).reshape(n, 8), weights))
        for w, b in self.encoder[1:]:
            e = e @ w.T
            e += b
            self._activate(e)
        if n == 1:
            np.copyto(mean, e[0])
            np.dot(one, layout.head_one, out=z)
            return self._head_tail()
        if n <= 4:  # a few binary maximums beat one reduction over the first axis
            np.maximum(e[0], e[1], out=best)
            for k in range(2, n):
                np.maximum(best, e[k], out=best)
        else:
            np.max(e, axis=0, out=best)
        average = self._mean_weights.get(n)
        if average is None:
            average = self._mean_weights[n] = np.full(n, 1.0 / n, np.float32)
        np.dot(average, e, out=mean)
        np.dot(layout.inputs, layout.head_any, out=z)
        return self._head_tail()

    def _head_tail(self) -> np.ndarray:
        """The squashed action from the head's first layer's output (``self._head_views[0]``)."""
        activate, views = self._activate, self._head_views
        for i, w in enumerate(self._head_aug):
            activate(views[i])
            np.dot(self._head_out[i], w, out=views[i + 1])
        zx, zy, _ = self._head_out[-1].tolist()
        return squash(zx, zy)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, 16 + 4K)``."""
        x = self.check_batch(obs)
        out = np.empty((x.shape[0], 2))
        for start in range(0, x.shape[0], CHUNK):
            self._act_chunk(x[start : start + CHUNK], out[start : start + CHUNK])
        return out

    def _act_chunk(self, x: np.ndarray, out: np.ndarray) -> None:
        """Actions of observations ``x (B, 16 + 4K)`` into ``out (B, 2)``, feature-major."""
        B, D = x.shape
        layout = self._layout(D)
        K, W = layout.slots, self._width
        xt = self._buffer("obs", D, B)
        np.copyto(xt, x.T)
        presence = xt[N_FIXED + 3 : N_FIXED + OBSTACLE_FIELDS * K : OBSTACLE_FIELDS]
        if K and not ((presence == 0.0) | (presence == 1.0)).all():
            out[:] = self._act_masked(x)
            return
        counts = presence.sum(axis=0, dtype=np.float32)
        order = None
        if K and (counts[1:] > counts[:-1]).any():
            # observations by descending slot count (stable: a sorted chunk keeps its order), so that those with
            # a j-th present slot are the first ranks[j]; gathering rows, then transposing, is the cheap order
            order = np.argsort(K - counts.astype(np.int16), kind="stable")
            np.copyto(xt, np.take(x, order, axis=0, out=self._buffer("sorted", B, D)).T)
            counts = counts[order]
        head_in = self._buffer("head_in", 2 * W + self._n_context + 1, B)  # [max | mean | context | 1]
        for first, stop, at in layout.runs:
            rows = slice(2 * W + at, 2 * W + at + stop - first)
            np.subtract(xt[first:stop], self._ctx_mean_rows[at : at + stop - first], out=head_in[rows])
        head_in[-1] = 1.0
        hist = np.bincount(counts.astype(np.intp), minlength=K + 1)
        ranks = [int(n) for n in B - np.cumsum(hist[:-1]) if n > 0]  # observations with more than j slots
        if ranks:
            self._pool(self._embed(xt, presence, counts, ranks, head_in[2 * W :]), counts, ranks, head_in)
        # the observations by their count: more than one obstacle, one (a shorter product), none (shorter still)
        n_any, n_many = [*ranks, 0, 0][:2]
        z = self._buffer("head0", self._head_any.shape[0], B)
        if n_many:
            np.matmul(self._head_any, head_in[:, :n_many], out=z[:, :n_many])
        if n_many < n_any:
            np.matmul(self._head_one, head_in[W:, n_many:n_any], out=z[:, n_many:n_any])
        if n_any < B:  # the pooled rows and the any-obstacle flag are 0
            np.matmul(self._head_none, head_in[2 * W :, n_any:], out=z[:, n_any:])
        for i, (w, b) in enumerate(self.head[1:]):
            self._activate(z)
            z = np.matmul(w, z, out=self._buffer(f"head{i + 1}", w.shape[0], B))
            z += b[:, None]
        zx, zy = z
        k = np.square(zx)
        k += np.square(zy)
        k += np.float32(1e-12)
        np.sqrt(k, out=k)
        k = np.tanh(k) / k
        if order is None:
            np.multiply(zx, k, out=out[:, 0])
            np.multiply(zy, k, out=out[:, 1])
        else:
            out[order, 0] = zx * k
            out[order, 1] = zy * k

    def _embed(
        self, xt: np.ndarray, presence: np.ndarray, counts: np.ndarray, ranks: list[int], context: np.ndarray
    ) -> np.ndarray:
        """Encoder outputs ``(W, n)`` of the n present slots of observations ``xt (16 + 4K, B)`` sorted by count.

        Block j (``ranks[j]`` columns) holds the j-th present slot of the first ``ranks[j]`` observations.
        ``context`` is the ``[context | 1]`` part of the head input.
        """
        B = xt.shape[1]
        K = presence.shape[0]
        if K == 1 or (presence[1:] <= presence[:-1]).all():
            # present slots first in every observation (as the env orders them): block j is slot j's entries
            cx, cy, r = (
                np.concatenate([xt[N_FIXED + OBSTACLE_FIELDS * j + field, :n] for j, n in enumerate(ranks)])
                for field in range(3)
            )
            px = np.concatenate([xt[4, :n] for n in ranks])
            py = np.concatenate([xt[5, :n] for n in ranks])
        else:
            present = np.flatnonzero(presence.T)  # observation · K + slot of the present slots, observation-major
            start = np.cumsum(counts[: ranks[0]], dtype=np.intp)
            start -= counts[: ranks[0]].astype(np.intp)
            pair = np.concatenate([present[start[:n] + j] for j, n in enumerate(ranks)])
            column = pair // K
            entry = (pair - column * K) * (OBSTACLE_FIELDS * B) + (N_FIXED * B) + column  # the slot's centre x
            values = xt.reshape(-1)
            cx, cy, r = values[entry], values[entry + B], values[entry + 2 * B]
            px, py = values[column + 4 * B], values[column + 5 * B]
        n, f32 = len(cx), np.float32
        m0, m1, m2, m3, m4, m5, m6 = (f32(m) for m in self._slot_mean)
        u = self._buffer("slots", len(COMPUTED) + context.shape[0], n)  # [7 centred slot features | context | 1]
        if self.margin:
            r += f32(self.margin)
        t = cx * px
        t += cy * py
        pp = np.square(px)
        pp += np.square(py)
        pp += f32(1e-9)
        t /= pp
        np.clip(t, 0.0, 1.0, out=t)
        ox = cx - t * px
        oy = cy - t * py
        d = np.square(ox)
        d += np.square(oy)
        np.maximum(d, f32(1e-12), out=d)
        np.sqrt(d, out=d)
        np.subtract(cx, m0, out=u[0])
        np.subtract(cy, m1, out=u[1])
        np.subtract(r, m2, out=u[2])
        np.subtract(d, r, out=u[3])
        u[3] -= m3
        np.subtract(t, m4, out=u[4])
        ox /= d
        oy /= d
        np.subtract(ox, m5, out=u[5])
        np.subtract(oy, m6, out=u[6])
        at = 0
        for rank in ranks:
            u[len(COMPUTED) :, at : at + rank] = context[:, :rank]
            at += rank
        e = self._activate(np.matmul(self._enc_batch, u, out=self._buffer("enc0", self._width0, n)))
        for i, (w, b) in enumerate(self.encoder[1:]):
            e = np.matmul(w, e, out=self._buffer(f"enc{i + 1}", w.shape[0], n))
            e += b[:, None]
            self._activate(e)
        return e

    def _pool(self, e: np.ndarray, counts: np.ndarray, ranks: list[int], head_in: np.ndarray) -> None:
        """Max- and mean-pool the blocks of :meth:`_embed` into the first ``2W`` rows of ``head_in``.

        An observation with one obstacle gets its embedding in the mean-pool rows only (see ``_head_one``).
        """
        W = self._width
        best, mean = head_in[:W], head_in[W : 2 * W]
        blocks, at = [], 0
        for rank in ranks:
            blocks.append(e[:, at : at + rank])
            at += rank
        first = blocks[0]
        n = ranks[1] if len(ranks) > 1 else 0
        mean[:, n : ranks[0]] = first[:, n:]
        if not n:
            return
        np.maximum(first[:, :n], blocks[1], out=best[:, :n])
        np.add(first[:, :n], blocks[1], out=mean[:, :n])
        for block, rank in zip(blocks[2:], ranks[2:], strict=True):
            np.maximum(best[:, :rank], block, out=best[:, :rank])
            np.add(mean[:, :rank], block, out=mean[:, :rank])
        mean[:, :n] /= counts[:n]

    def _slots(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised slot features ``(B, K, 8)`` (zero for absent slots) and the mask ``(B, K)``."""
        K = (obs.shape[1] - 16) // 4
        slots = obs[:, 13 : 13 + 4 * K].reshape(obs.shape[0], K, 4)
        p = obs[:, None, 4:6]
        centre, present = slots[..., :2], slots[..., 3]
        radius = slots[..., 2] + self.margin * present
        t = np.clip((centre * p).sum(-1) / ((p * p).sum(-1) + 1e-9), 0.0, 1.0)
        offset = centre - t[..., None] * p
        distance = np.sqrt(np.maximum((offset * offset).sum(-1), 1e-12))
        unit = offset / distance[..., None] * present[..., None]
        features = np.concatenate(
            [centre, radius[..., None], present[..., None], ((distance - radius) * present)[..., None],
             (t * present)[..., None], unit], axis=-1,
        )  # fmt: skip
        features = (features - self.stats["slot_mean"]) / self.stats["slot_std"] * present[..., None]
        return features.astype(np.float32), present

    def _act_masked(self, x: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` by the literal masked computation of the torch module (any presence values)."""
        activate = ACTIVATIONS[self.activation]
        context = ((x[:, self._index(x.shape[1])] - self.stats["ctx_mean"]) / self.stats["ctx_std"]).astype(np.float32)
        slots, mask = self._slots(x)
        b0 = self.encoder[0][1]
        h = activate(slots @ self._w_slot.T + (context @ self._w_ctx.T + b0)[:, None, :])
        for w, b in self.encoder[1:]:
            h = activate(h @ w.T + b)
        m = mask[..., None]
        count = m.sum(1)
        mean = (h * m).sum(1) / np.maximum(count, 1.0)
        best = (h * m - (1.0 - m) * 1e9).max(1) if h.shape[1] else mean
        best = best * (count > 0.5)
        z = np.concatenate([context, best, mean, (count > 0.5).astype(np.float32)], axis=1)
        last = len(self.head) - 1
        for i, (w, b) in enumerate(self.head):
            z = z @ w.T + b
            if i < last:
                z = activate(z)
        r = np.sqrt((z * z).sum(axis=1, keepdims=True) + 1e-12)
        return (z * (np.tanh(r) / r)).astype(np.float64)


def numpy_set_policy(policy: Any) -> NumpySetPolicy:
    """The :class:`NumpySetPolicy` of a :class:`training.set_policy.SetPolicy`."""

    def layers(sequential: Any) -> Layers:
        linear = [m for m in sequential if hasattr(m, "weight")]  # activations have no parameters
        return [(m.weight.detach().cpu().numpy(), m.bias.detach().cpu().numpy()) for m in linear]

    names = ("index", "ctx_mean", "ctx_std", "slot_mean", "slot_std")
    stats = {name: getattr(policy, name).detach().cpu().numpy() for name in names}
    meta = export_meta(policy)
    return NumpySetPolicy(
        layers(policy.core.encoder), layers(policy.core.head), policy.config.activation, stats, policy.obs_dim,
        policy.obstacle_margin, meta,
    )  # fmt: skip


def set_arrays(deployed: NumpySetPolicy) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the header of an export."""
    arrays: dict[str, np.ndarray] = dict(deployed.stats)
    for part, layers in (("enc", deployed.encoder), ("head", deployed.head)):
        for i, (w, b) in enumerate(layers):
            arrays[f"{part}_W{i}"], arrays[f"{part}_b{i}"] = w, b
    header = {"format": FORMAT, "activation": deployed.activation, "obs_dim": deployed.trained_dim,
              "margin": deployed.margin, "meta": deployed.meta}  # fmt: skip
    return arrays, header


def from_arrays(arrays: dict[str, np.ndarray], header: dict[str, Any]) -> NumpySetPolicy:
    """A :class:`NumpySetPolicy` from the arrays and header of an export (:func:`set_arrays`)."""

    def layers(part: str) -> Layers:
        count = sum(1 for key in arrays if key.startswith(f"{part}_W"))
        return [(arrays[f"{part}_W{i}"], arrays[f"{part}_b{i}"]) for i in range(count)]

    stats = {name: arrays[name] for name in ("index", "ctx_mean", "ctx_std", "slot_mean", "slot_std")}
    return NumpySetPolicy(
        layers("enc"), layers("head"), header["activation"], stats, int(header["obs_dim"]), float(header["margin"]),
        header["meta"],
    )  # fmt: skip
