"""The numba kernels of the numpy forwards (compiled once per process, cached on disk).

One idea: the per-row loops that replace numpy's per-operation calls at B = 1."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

KERNELS: dict[str, Any] = {}
#: reassociation only (vectorised dot products); no assumption about NaN or inf, which the masks use
FASTMATH = {"reassoc", "contract", "nsz"}


def compiled_kernels() -> dict[str, Any] | None:
    """The compiled forwards (numba, ``cache=True``; one call per batch instead of one numpy call
    per operation), None when numba does not import. They read the weight arrays in place, so
    views of live parameters stay current. Accumulation order differs from BLAS (float32 rounding)."""
    if "qnet" not in KERNELS:
        try:
            from numba import njit
        except ImportError:
            KERNELS["qnet"] = None
            return None

        @njit(cache=True, fastmath=FASTMATH)
        def linear(w, b, x, act):  # pragma: no cover - compiled
            """act(W x + b) for W (out, in) (torch's Linear layout); act 0 none, 1 relu, 2 tanh."""
            out = np.empty(w.shape[0], np.float32)
            for o in range(w.shape[0]):
                acc = np.float32(0.0)
                for i in range(w.shape[1]):
                    acc += w[o, i] * x[i]
                acc += b[o]
                if act == 1:
                    acc = max(acc, np.float32(0.0))
                elif act == 2:
                    acc = np.tanh(acc)
                out[o] = acc
            return out

        @njit(cache=True, fastmath=FASTMATH)
        def qnet(x, valid, enc_w, enc_b, sc_w, sc_b, act, meanmax, q):  # pragma: no cover - compiled
            n, n_j = x.shape[0], x.shape[1]
            n_enc, n_sc = len(enc_w), len(sc_w)
            d = enc_w[n_enc - 1].shape[0]
            h = np.zeros((n_j, d), np.float32)
            w0, b0 = sc_w[0], sc_b[0]
            for b in range(n):
                count = 0
                for j in range(n_j):
                    if valid[b, j]:
                        cur = x[b, j].copy()
                        for k in range(n_enc):
                            cur = linear(enc_w[k], enc_b[k], cur, act)
                        h[j] = cur
                        count += 1
                ctx_proj = b0.copy()                         # psi's first layer on the pooled context
                if meanmax:
                    ctx = np.zeros(2 * d, np.float32)
                    mx = np.full(d, -np.inf, np.float32)
                    for j in range(n_j):
                        if valid[b, j]:
                            for c in range(d):
                                ctx[c] += h[j, c]
                                mx[c] = max(mx[c], h[j, c])
                    for c in range(d):
                        ctx[c] = ctx[c] / np.float32(max(count, 1))
                        ctx[d + c] = mx[c] if count > 0 else np.float32(0.0)
                    for o in range(w0.shape[0]):
                        acc = np.float32(0.0)
                        for i in range(2 * d):
                            acc += w0[o, d + i] * ctx[i]
                        ctx_proj[o] += acc
                for j in range(n_j):
                    if not valid[b, j]:
                        q[b, j] = -np.inf
                        continue
                    cur = np.empty(w0.shape[0], np.float32)
                    for o in range(w0.shape[0]):
                        acc = np.float32(0.0)
                        for i in range(d):
                            acc += w0[o, i] * h[j, i]
                        cur[o] = acc + ctx_proj[o]
                    for k in range(1, n_sc):
                        if act == 1:
                            cur = np.maximum(cur, np.float32(0.0))
                        else:
                            cur = np.tanh(cur)
                        cur = linear(sc_w[k], sc_b[k], cur, 0)
                    q[b, j] = cur[0]

        @njit(cache=True)
        def stacked(x, groups, ws, bs, act, out):  # pragma: no cover - compiled
            """Rows of x (M, in) through the (G, in, out) layers of their group (act between layers)."""
            n_l = len(ws)
            for r in range(x.shape[0]):
                g = groups[r]
                cur = x[r].copy()
                for k in range(n_l):
                    w, bias = ws[k], bs[k]
                    nxt = bias[g].copy()
                    for i in range(w.shape[1]):
                        xi = cur[i]
                        if xi != 0.0:
                            for o in range(w.shape[2]):
                                nxt[o] += xi * w[g, i, o]
                    if k < n_l - 1:
                        if act == 1:
                            nxt = np.maximum(nxt, np.float32(0.0))
                        else:
                            nxt = np.tanh(nxt)
                    cur = nxt
                out[r] = cur

        @njit(cache=True)
        def residual(obs, x, speed, heading, out):  # pragma: no cover - compiled
            """The residual head (float32, as :func:`agents.lower.heads.residual_action`)."""
            one, two, pi = np.float32(1.0), np.float32(2.0), np.float32(math.pi)
            for r in range(x.shape[0]):
                rx, ry = obs[r, 2], obs[r, 3]
                if rx == 0.0 and ry == 0.0:
                    out[r, 0], out[r, 1] = -one, np.float32(0.0)
                    continue
                psi = np.arctan2(ry, rx) / pi
                a0 = one - speed * np.tanh(x[r, 0])
                out[r, 0] = min(max(a0, -one), one)
                out[r, 1] = np.remainder(psi + heading * np.tanh(x[r, 1]) + one, two) - one

        KERNELS.update(qnet=qnet, stacked=stacked, residual=residual)
    return KERNELS if KERNELS.get("qnet") is not None else None


ACT_CODE = {"relu": 1, "tanh": 2}
