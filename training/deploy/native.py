"""A policy as one self-contained C file: a controller with no runtime at all, and the fastest ``act(obs)``.

:func:`c_source` writes the network of a numpy runtime (:class:`~training.deploy.numpy_set.NumpySetPolicy` or
:class:`~training.deploy.numpy.NumpyPolicy`, and so of any policy of :mod:`training.policy`) as C99 with its
weights as constant arrays and two functions,

.. code-block:: c

    int hrc_policy_act(const double *obs, int obs_dim, double *action);            /* one observation */
    int hrc_policy_act_batch(const double *obs, int n, int obs_dim, double *actions);  /* n, row-major */

which return 0, or 1 for an ``obs_dim`` the network does not take. The file needs only ``<math.h>``, so it
compiles into a robot's own controller (``hrc export POLICY.pt OUT --formats c``). The computation is the torch
module's in float32 with the squash in double:

* a set policy (:class:`training.set_policy.SetPolicy`): the context entries normalised, each present slot's
  features (relative centre, radius with the margin, presence, clearance to the payload segment, closest-point
  parameter, unit vector) through the shared encoder, the masked max- and mean-pool, the head and the radial
  squash; like the module it takes any number of obstacle slots K, and presence flags other than 0 and 1 weigh
  the pooling as the module's masks do. Slots with presence 0 are skipped (their masked terms are exact zeros
  and a max-pool candidate of −10⁹ that never wins);
* an MLP (:class:`training.policy.MLPPolicy`): its folded layers (normalisation and margin in the first), on
  the observation and, if it was trained with them, the segment features of :func:`hrc_env.networks.segment_features`.

For speed the set policy's first encoder layer is split into its slot and context columns (the context part is
computed once per observation), every layer is an ``axpy`` over the transposed weights (vectorisable without
reassociating sums, so the result does not depend on the compiler's choices), and with GCC on x86-64 Linux
the layer and activation kernels are cloned for AVX-512 and AVX2 and chosen at load time (``target_clones``,
which needs glibc's ifunc; elsewhere, or with ``-DHRC_NO_CLONES``, one baseline kernel); every clone computes the
same bits, since none reassociates a sum or fuses a multiply-add (``-ffp-contract=off``).

:class:`NativePolicy` compiles the source with gcc (cached on disk by its hash, like the solver's kernels,
:func:`experts.mcp.kernels.shared_library`) and calls it through ``ctypes`` behind the project's ``act(obs)``;
``scripts/bench_policy.py`` times it beside the numpy export and the expert, and
``tests/training/deploy/test_native.py`` checks it against the numpy export and torch.
"""

from __future__ import annotations

import ctypes
import json
from pathlib import Path
from typing import Any

import numpy as np

from experts.mcp.kernels import shared_library
from training.deploy.base import DeployedPolicy
from training.deploy.numpy import NumpyPolicy, numpy_policy
from training.deploy.numpy_set import NumpySetPolicy

CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")
"""Flags of the compiled controller: -O3 vectorises the layer loops (the source is small, so it builds in about a
second); no contraction into fused multiply-adds, so that every CPU computes the same bits."""

ACTIVATIONS_C = {
    "tanh": "fast_tanh(v)",
    "relu": "(v > 0.0f ? v : 0.0f)",
    "elu": "(v > 0.0f ? v : expm1f(v))",
    "silu": "(v / (1.0f + expf(-v)))",
}
"""The C expression of each activation of :data:`hrc_env.networks.ACTIVATIONS` on a float ``v``."""

_COMMON = r"""
/* GCC's function multiversioning needs ifunc, i.e. glibc (<math.h> above defines __GLIBC__ there). */
#if !defined(HRC_NO_CLONES) && defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__)
#ifndef HRC_CLONE_TARGETS
#define HRC_CLONE_TARGETS "avx512f", "avx2", "default"
#endif
#define HRC_CLONES __attribute__((target_clones(HRC_CLONE_TARGETS)))
#else
#define HRC_CLONES
#endif

/* tanh by the rational approximation of Eigen's generic_fast_tanh_float (within 5e-7 of tanh on all floats,
 * and tanh(x) = x below 4e-4): arithmetic only, so the activation loop vectorises, where tanhf is a library call
 * per entry. */
static float fast_tanh(float v) {
    const float c = 7.90531110763549805f, x = v < -c ? -c : (v > c ? c : v), x2 = x * x;
    float p = -2.76076847742355e-16f, q;
    if (fabsf(v) < 4e-4f) return v;
    p = x2 * p + 2.00018790482477e-13f;
    p = x2 * p + -8.60467152213735e-11f;
    p = x2 * p + 5.12229709037114e-08f;
    p = x2 * p + 1.48572235717979e-05f;
    p = x2 * p + 6.37261928875436e-04f;
    p = x2 * p + 4.89352455891786e-03f;
    p = x * p;
    q = x2 * 1.19825839466702e-06f + 1.18534705686654e-04f;
    q = x2 * q + 2.26843463243900e-03f;
    q = x2 * q + 4.89352518554385e-03f;
    return p / q;
}

/* y = b + W x for W stored transposed (n_in rows of n_out): an axpy per input over blocks of 32 outputs, whose
 * accumulators stay in vector registers; vectorisable as it is (no sum is reassociated). */
#define HRC_BLOCK 32
HRC_CLONES static void dense(const float *wt, const float *b, const float *x, int n_in, int n_out, float *y) {
    int i, o, o0;
    for (o0 = 0; o0 + HRC_BLOCK <= n_out; o0 += HRC_BLOCK) {
        float acc[HRC_BLOCK];
        for (o = 0; o < HRC_BLOCK; o++) acc[o] = b[o0 + o];
        for (i = 0; i < n_in; i++) {
            const float xi = x[i], *w = wt + (long)i * n_out + o0;
            for (o = 0; o < HRC_BLOCK; o++) acc[o] += w[o] * xi;
        }
        for (o = 0; o < HRC_BLOCK; o++) y[o0 + o] = acc[o];
    }
    for (o = o0; o < n_out; o++) {
        float acc = b[o];
        for (i = 0; i < n_in; i++) acc += wt[(long)i * n_out + o] * x[i];
        y[o] = acc;
    }
}

HRC_CLONES static void activate(float *y, int n) {
    int o;
    for (o = 0; o < n; o++) {
        const float v = y[o];
        y[o] = ACTIVATION;
    }
}

/* A stack of layers on x, an activation after every one but the last; returns the buffer of its output. */
static const float *forward(const float *const *wt, const float *const *b, const int *out, int n, const float *x,
                            int width, float hidden[2][MAX_WIDTH]) {
    int l;
    for (l = 0; l < n; l++) {
        dense(wt[l], b[l], x, width, out[l], hidden[l % 2]);
        if (l < n - 1) activate(hidden[l % 2], out[l]);
        x = hidden[l % 2];
        width = out[l];
    }
    return x;
}

/* The radial squash z·tanh(‖z‖)/‖z‖ of the two outputs, in double (inside the unit disc); returns 0. */
static int squash(const float *z, double *action) {
    const double zx = z[0], zy = z[1], r = sqrt(zx * zx + zy * zy + 1e-12), k = tanh(r) / r;
    action[0] = zx * k;
    action[1] = zy * k;
    return 0;
}

"""

_SET_ACT = r"""int hrc_policy_act(const double *obs, int obs_dim, double *action) {
    float ctx[N_CTX], base[W_ENC0], hidden[2][MAX_WIDTH], best[W_EMB], sum[W_EMB], head_in[N_HEAD_IN];
    float f[8];
    float px, py, pp, count = 0.0f;
    int K, shift, i, j, l;
    if (obs_dim < 16 || (obs_dim - 16) % 4 != 0) return 1;
    K = (obs_dim - 16) / 4;
    shift = obs_dim - TRAINED_DIM;
    for (i = 0; i < N_CTX; i++) {
        const int at = CTX_INDEX[i] >= TRAINED_DIM - 3 ? CTX_INDEX[i] + shift : CTX_INDEX[i];
        ctx[i] = ((float)obs[at] - CTX_MEAN[i]) / CTX_STD[i];
    }
    dense(ENC0_CTX, ENC0_B, ctx, N_CTX, W_ENC0, base);
    for (i = 0; i < W_EMB; i++) {
        best[i] = -1e9f;
        sum[i] = 0.0f;
    }
    px = (float)obs[4];
    py = (float)obs[5];
    pp = px * px + py * py + 1e-9f;
    for (j = 0; j < K; j++) {
        const double *slot = obs + 13 + 4 * j;
        const float m = (float)slot[3];
        float cx, cy, radius, t, ox, oy, d;
        const float *x;
        int width;
        if (m == 0.0f) continue;
        cx = (float)slot[0];
        cy = (float)slot[1];
        radius = (float)slot[2] + MARGIN * m;
        t = (cx * px + cy * py) / pp;
        t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
        ox = cx - t * px;
        oy = cy - t * py;
        d = ox * ox + oy * oy;
        d = sqrtf(d < 1e-12f ? 1e-12f : d);
        f[0] = cx;
        f[1] = cy;
        f[2] = radius;
        f[3] = m;
        f[4] = (d - radius) * m;
        f[5] = t * m;
        f[6] = ox / d * m;
        f[7] = oy / d * m;
        for (i = 0; i < 8; i++) f[i] = (f[i] - SLOT_MEAN[i]) / SLOT_STD[i] * m;
        dense(ENC0_SLOT, base, f, 8, W_ENC0, hidden[0]);
        activate(hidden[0], W_ENC0);
        x = hidden[0];
        width = W_ENC0;
        for (l = 1; l < N_ENC; l++) {
            dense(ENC_WT[l], ENC_B[l], x, width, ENC_OUT[l], hidden[l % 2]);
            activate(hidden[l % 2], ENC_OUT[l]);
            x = hidden[l % 2];
            width = ENC_OUT[l];
        }
        for (i = 0; i < W_EMB; i++) {
            const float e = x[i] * m, candidate = e - (1.0f - m) * 1e9f;
            sum[i] += e;
            if (candidate > best[i]) best[i] = candidate;
        }
        count += m;
    }
    for (i = 0; i < N_CTX; i++) head_in[i] = ctx[i];
    for (i = 0; i < W_EMB; i++) {
        head_in[N_CTX + i] = count > 0.5f ? best[i] : 0.0f;
        head_in[N_CTX + W_EMB + i] = sum[i] / (count > 1.0f ? count : 1.0f);
    }
    head_in[N_HEAD_IN - 1] = count > 0.5f ? 1.0f : 0.0f;
    return squash(forward(HEAD_WT, HEAD_B, HEAD_OUT, N_HEAD, head_in, N_HEAD_IN, hidden), action);
}

"""

_MLP_ACT = r"""int hrc_policy_act(const double *obs, int obs_dim, double *action) {
    float x[N_IN], hidden[2][MAX_WIDTH];
    int i, j;
    if (obs_dim != OBS_DIM) return 1;
    for (i = 0; i < OBS_DIM; i++) x[i] = (float)obs[i];
    if (N_GEOMETRY > 0) { /* segment_features: clearance, t, unit vector of every slot, zero if absent */
        const float px = x[4], py = x[5], pp = px * px + py * py + 1e-9f;
        for (j = 0; j < N_GEOMETRY; j++) {
            const float *slot = x + OBS_DIM - 4 * N_GEOMETRY - 3 + 4 * j;
            const float cx = slot[0], cy = slot[1], radius = slot[2], m = slot[3];
            float t = (cx * px + cy * py) / pp, ox, oy, d;
            t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
            ox = cx - t * px;
            oy = cy - t * py;
            d = sqrtf(ox * ox + oy * oy + 1e-9f);
            x[OBS_DIM + j] = (d - radius) * m;
            x[OBS_DIM + N_GEOMETRY + j] = t * m;
            x[OBS_DIM + 2 * N_GEOMETRY + 2 * j] = ox / d * m;
            x[OBS_DIM + 2 * N_GEOMETRY + 2 * j + 1] = oy / d * m;
        }
    }
    return squash(forward(LAYER_WT, LAYER_B, LAYER_OUT, N_LAYERS, x, N_IN, hidden), action);
}

"""

_BATCH = r"""int hrc_policy_act_batch(const double *obs, int n, int obs_dim, double *actions) {
    int i;
    for (i = 0; i < n; i++)
        if (hrc_policy_act(obs + (long)i * obs_dim, obs_dim, actions + 2 * i)) return 1;
    return 0;
}
"""


def _floats(name: str, values: np.ndarray) -> str:
    """A ``static const float`` array definition (exact: ``repr`` of each float32 as a float literal)."""
    flat = np.asarray(values, np.float32).ravel()
    body = ",".join(f"{float(v)!r}f" for v in flat)
    return f"static const float {name}[{max(flat.size, 1)}] = {{{body or '0.0f'}}};"


def _ints(name: str, values: Any) -> str:
    flat = [int(v) for v in np.asarray(values).ravel()]
    return f"static const int {name}[{max(len(flat), 1)}] = {{{','.join(map(str, flat)) or '0'}}};"


def c_source(policy: NumpySetPolicy | NumpyPolicy) -> str:
    """The C99 source of ``policy`` (see the module docstring); deterministic, so its hash names its build."""
    if not isinstance(policy, NumpySetPolicy | NumpyPolicy):
        raise TypeError(f"policy must be a numpy runtime (numpy_policy of a policy), got {type(policy).__name__}")
    if isinstance(policy, NumpySetPolicy):
        parts, stats = [("encoder", policy.encoder), ("head", policy.head)], policy.stats
    else:
        parts, stats = [("layers", policy.layers)], {}
    _check_layers(parts, stats)
    header = json.dumps({"meta": policy.meta, "activation": policy.activation}, sort_keys=True, default=str)
    kind = "set policy" if isinstance(policy, NumpySetPolicy) else "MLP policy"
    lines = [
        f"/* Generated by training.deploy.native: a {kind} of the hrc payload-carry task (see its docstring).",
        " * Compile with -O3 -ffp-contract=off for the reference bits (no fused multiply-adds).",
        f" * {header.replace('*/', '* /')} */",
        "#include <math.h>",
        f"#define ACTIVATION {ACTIVATIONS_C[policy.activation]}",
    ]
    if isinstance(policy, NumpyPolicy):
        layers = policy.layers
        lines += [
            f"#define OBS_DIM {policy.obs_dim}",
            f"#define N_GEOMETRY {policy.geometry}",
            f"#define N_IN {layers[0][0].shape[1]}",
            f"#define N_LAYERS {len(layers)}",
            f"#define MAX_WIDTH {max(w.shape[0] for w, _ in layers)}",
            *_layer_arrays("LAYER", layers),
        ]
        return "\n".join(lines) + "\n" + _COMMON + _MLP_ACT + _BATCH
    encoder, head = policy.encoder, policy.head
    w0 = encoder[0][0]
    widths = [w.shape[0] for w, _ in encoder] + [w.shape[0] for w, _ in head]
    lines += [
        f"#define TRAINED_DIM {policy.trained_dim}",
        f"#define N_CTX {len(stats['index'])}",
        f"#define W_ENC0 {w0.shape[0]}",
        f"#define W_EMB {encoder[-1][0].shape[0]}",
        f"#define N_ENC {len(encoder)}",
        f"#define N_HEAD {len(head)}",
        f"#define N_HEAD_IN {head[0][0].shape[1]}",
        f"#define MAX_WIDTH {max(widths)}",
        f"#define MARGIN {float(np.float32(policy.margin))!r}f",
        _ints("CTX_INDEX", stats["index"]),
        _floats("CTX_MEAN", stats["ctx_mean"]),
        _floats("CTX_STD", stats["ctx_std"]),
        _floats("SLOT_MEAN", stats["slot_mean"]),
        _floats("SLOT_STD", stats["slot_std"]),
        _floats("ENC0_SLOT", w0[:, :8].T),  # the first encoder layer, split into its slot and context columns
        _floats("ENC0_CTX", w0[:, 8:].T),
        *_layer_arrays("ENC", encoder, first="ENC0_CTX"),
        *_layer_arrays("HEAD", head),
    ]
    return "\n".join(lines) + "\n" + _COMMON + _SET_ACT + _BATCH


def _layer_arrays(part: str, layers: list, first: str | None = None) -> list[str]:
    """The transposed weights, biases and widths of ``layers`` (``first``: an array standing in for layer 0's)."""
    lines = []
    for i, (w, b) in enumerate(layers):
        if not (i == 0 and first):
            lines.append(_floats(f"{part}{i}_WT", w.T))
        lines.append(_floats(f"{part}{i}_B", b))
    refs = ", ".join(first if i == 0 and first else f"{part}{i}_WT" for i in range(len(layers)))
    biases = ", ".join(f"{part}{i}_B" for i in range(len(layers)))
    return [
        *lines,
        f"static const float *const {part}_WT[{len(layers)}] = {{{refs}}};",
        f"static const float *const {part}_B[{len(layers)}] = {{{biases}}};",
        _ints(f"{part}_OUT", [w.shape[0] for w, _ in layers]),
    ]


def _check_layers(parts: list, stats: dict[str, np.ndarray]) -> None:
    """``ValueError`` unless the layers chain and every weight and statistic is finite (the C checks no bounds)."""
    for part, layers in parts:
        width = None
        for i, (w, b) in enumerate(layers):
            if b.shape != (w.shape[0],):
                raise ValueError(f"{part} layer {i}: bias of shape {b.shape} for {w.shape[0]} outputs")
            if width is not None and w.shape[1] != width:
                raise ValueError(f"{part} layer {i} takes {w.shape[1]} inputs, the layer before gives {width}")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"{part} layer {i}: weights must be finite")
            width = w.shape[0]
    for name, values in stats.items():
        if not np.all(np.isfinite(np.asarray(values, float))):
            raise ValueError(f"stats[{name!r}] must be finite")


C_HEADER = """/* The controller of a C export of an hrc policy (training.deploy.native). */
#ifndef HRC_POLICY_H
#define HRC_POLICY_H
/* The normalized action (2 entries, inside the unit disc) for a robot observation of obs_dim entries (a set
 * policy: any 16 + 4K; an MLP: the size it was trained on); returns 0, or 1 for another obs_dim. */
int hrc_policy_act(const double *obs, int obs_dim, double *action);
/* The same for n observations stored row after row; actions has 2n entries. */
int hrc_policy_act_batch(const double *obs, int n, int obs_dim, double *actions);
#endif
"""


def export_c(policy: Any, path: str | Path) -> Path:
    """Write ``policy`` (a policy or its numpy runtime) as ``path`` (``.c``) and its ``.h``."""
    deployed = policy if isinstance(policy, NumpySetPolicy | NumpyPolicy) else numpy_policy(policy)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(c_source(deployed))
    path.with_suffix(".h").write_text(C_HEADER)
    return path


class NativePolicy(DeployedPolicy):
    """``act(obs)`` of a policy compiled from :func:`c_source` (no torch, no numpy kernels per call).

    ``act`` writes into a buffer it reuses: one instance serves one thread at a time. A slot with presence 0 is
    skipped entirely, so non-finite values in an absent slot do not reach the action (as in the numpy export's
    batch path; torch propagates them).

    Args:
        policy: The numpy runtime to compile (:class:`NumpySetPolicy` or :class:`NumpyPolicy`; its metadata and
            margin carry over).
        cache_dir: Directory of the compiled library; ``None`` uses the solver's cache (``$HRC_MCP_CACHE`` or
            ``~/.cache/hrc_game/mcp``).
        flags: The gcc flags (``-DHRC_NO_CLONES`` builds the baseline x86-64 kernels only).

    Raises:
        ValueError: the layers do not chain, or a weight or statistic is not finite.
        RuntimeError: gcc is not available or the build failed (use the numpy export instead).
    """

    def __init__(
        self, policy: NumpySetPolicy | NumpyPolicy, cache_dir: str | None = None, flags: tuple[str, ...] = CFLAGS
    ) -> None:
        self.source = c_source(policy)
        self.cache_dir, self.flags = cache_dir, tuple(flags)
        library = shared_library(self.source, cache_dir, self.flags)
        if library is None and "-DHRC_NO_CLONES" not in self.flags:  # e.g. a toolchain without ifunc
            library = shared_library(self.source, cache_dir, (*self.flags, "-DHRC_NO_CLONES"))
        lib = None
        if library is not None:
            try:
                lib = ctypes.CDLL(str(library))
            except OSError:  # a damaged cached library
                lib = None
        if lib is None:
            raise RuntimeError("the C policy needs gcc to build; use the numpy export (policy.npz) instead")
        self._lib = lib
        self._act = self._lib.hrc_policy_act
        self._act.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        self._act.restype = ctypes.c_int
        self._batch = self._lib.hrc_policy_act_batch
        self._batch.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_void_p]
        self._batch.restype = ctypes.c_int
        self._out = np.zeros(2)
        self._out_address = self._out.ctypes.data
        self.policy = policy
        if isinstance(policy, NumpySetPolicy):
            super().__init__(policy.trained_dim, policy.meta, any_slots=True)
        else:
            super().__init__(policy.obs_dim, policy.meta)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # the library handle does not pickle: the copy loads it again (from the cache)
        return type(self), (self.policy, self.cache_dir, self.flags)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        x = self.check_obs(obs, np.float64)
        if not x.flags.c_contiguous:
            x = np.ascontiguousarray(x)
        self._act(x.ctypes.data, x.shape[0], self._out_address)
        return self._out.copy()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, 16 + 4K)``."""
        x = self.check_batch(obs, np.float64)
        out = np.empty((x.shape[0], 2))
        self._batch(x.ctypes.data, x.shape[0], x.shape[1], out.ctypes.data)
        return out


def native_policy(policy: Any, cache_dir: str | None = None) -> NativePolicy:
    """The compiled controller of a policy, of its numpy runtime, or of an exported ``.npz`` path."""
    if isinstance(policy, str | Path):
        from training.deploy.numpy import load_numpy

        policy = load_numpy(policy)
    if not isinstance(policy, NumpySetPolicy | NumpyPolicy):
        policy = numpy_policy(policy)
    return NativePolicy(policy, cache_dir)
