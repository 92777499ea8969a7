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

        @njit(cache=True)
        def unit2(x, y):  # pragma: no cover - compiled
            n = math.sqrt(x * x + y * y)
            if n > 1e-12:
                return x / n, y / n
            return 0.0, 0.0

        @njit(cache=True)
        def repulsion(x, y, radius):  # pragma: no cover - compiled
            d2 = x * x + y * y
            if d2 < radius * radius and d2 > 1e-12:
                return -x / d2, -y / d2
            return 0.0, 0.0

        @njit(cache=True)
        def intercept(obs, x, p, pos_scale, speed, heading, out):  # pragma: no cover - compiled
            """The intercept head (as :func:`agents.lower.heads.intercept_action`): the interception
            teacher in float64, operation for operation as the numpy teacher, then the float32
            correction. ``p``: the teacher's parameters in ``TEACHER_FIELDS`` order."""
            one, two = np.float32(1.0), np.float32(2.0)
            for r in range(x.shape[0]):
                if obs[r, 2] == 0.0 and obs[r, 3] == 0.0:
                    out[r, 0], out[r, 1] = -one, np.float32(0.0)
                    continue
                px, py = np.float64(obs[r, 0]) * p[2], np.float64(obs[r, 1]) * p[3]
                rx, ry = np.float64(obs[r, 2]) * pos_scale, np.float64(obs[r, 3]) * pos_scale
                ex, ey = px + rx, py + ry
                tx, ty = p[0] - ex, p[1] - ey
                route_len = math.sqrt(tx * tx + ty * ty)
                ux, uy = unit2(tx, ty)
                along = (px - ex) * ux + (py - ey) * uy
                fx, fy = ex + ux * along, ey + uy * along
                lateral = math.sqrt((px - fx) * (px - fx) + (py - fy) * (py - fy))
                dist = math.sqrt(rx * rx + ry * ry)
                if along > 0.0 and along < route_len and dist > p[5] and lateral > p[4]:
                    ax, ay = fx - px, fy - py
                else:                                        # lead_point: 0.8 s per m per m/s, at most 3 s
                    vx, vy = np.float64(obs[r, 10]), np.float64(obs[r, 11])
                    t = min(0.8 * dist / max(math.sqrt(vx * vx + vy * vy), 1e-9), 3.0)
                    ax, ay = rx + vx * t, ry + vy * t
                hx, hy = unit2(ax, ay)
                if p[6] > 0.0:
                    ox, oy = repulsion(np.float64(obs[r, 6]) * pos_scale, np.float64(obs[r, 7]) * pos_scale,
                                       2.0 * p[7])
                    nx, ny = repulsion(np.float64(obs[r, 4]) * pos_scale, np.float64(obs[r, 5]) * pos_scale,
                                       2.0 * p[8])
                    hx, hy = unit2(hx + p[6] * (ox + nx), hy + p[6] * (oy + ny))
                if hx == 0.0 and hy == 0.0:
                    t0, t1 = -one, np.float32(0.0)
                else:
                    t0, t1 = one, np.float32(math.atan2(hy, hx) / math.pi)
                a0 = t0 - speed * np.tanh(x[r, 0])
                out[r, 0] = min(max(a0, -one), one)
                a1 = t1 + heading * np.tanh(x[r, 1])
                if abs(a1) > one:
                    a1 = np.remainder(a1 + one, two) - one
                out[r, 1] = a1

        KERNELS.update(qnet=qnet, stacked=stacked, residual=residual, intercept=intercept)
    return KERNELS if KERNELS.get("qnet") is not None else None


ACT_CODE = {"relu": 1, "tanh": 2}
