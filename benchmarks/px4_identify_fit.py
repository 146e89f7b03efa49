# ruff: noqa: E402, E741, B905, RUF005, RUF059, B007, E731, B023  (analysis script, kept as run)
"""Fit PX4 SIH velocity-step responses recorded by px4_identify.py (docs/runtime.md).

    .venv/bin/python benchmarks/px4_identify_fit.py out/px4_identify/NAME.npz AXIS [src]

AXIS: e|n ; src: ekf (LOCAL_POSITION_NED, default) | gt (HIL_STATE_QUATERNION ground truth).
Models (unit-step responses h, delay L, gain K, bias b; superposed over every set-point change):
  FOPDT  K(1-exp(-(t-L)/tau))
  SOPDT  K*second-order(wn, zeta) delayed L
  2TC    K(1 - a exp(-(t-L)/t1) - (1-a) exp(-(t-L)/t2))
         (fast + slow: P against drag + integrator)
  PX4    the textbook loop (P s + I)/((1+D) s^2 + (P+kdv) s + I) with PX4's gains,
         delay L (fit L only)
"""

import sys

import numpy as np

DT = 0.02
import os

WIN = float(os.environ.get("WIN", "14.9"))  # per-step fit window after each change [s]


def load(path, axis, src="ekf"):
    d = np.load(path)
    st = float(d["start"])
    S = d["sp"]
    col = {"n": 1, "e": 2}[axis]
    ts, u = S[:, 0] - st, S[:, col]
    if src == "gt":
        G = d["gt"]
        _, iu = np.unique(G[:, 0], return_index=True)
        G = G[iu]
        tm, y = G[:, 0] - st, G[:, {"n": 4, "e": 5}[axis]]
    else:
        L = d["lpos"]
        _, iu = np.unique(L[:, 0], return_index=True)
        L = L[iu]
        tm, y = L[:, 0] - st, L[:, {"n": 4, "e": 5}[axis]]
    ch = np.where(np.abs(np.diff(u)) > 1e-6)[0] + 1
    return ts, u, tm, y, ch, float(d["steps_at"]), d


def h_fo(t, tau):
    return np.where(t > 0, 1 - np.exp(-np.clip(t, 0, None) / tau), 0.0)


def h_so(t, wn, z):
    tt = np.clip(t, 0, None)
    if z < 1:
        wd = wn * np.sqrt(1 - z * z)
        phi = np.arccos(z)
        r = 1 - np.exp(-z * wn * tt) / np.sqrt(1 - z * z) * np.sin(wd * tt + phi)
    elif abs(z - 1) < 1e-6:
        r = 1 - np.exp(-wn * tt) * (1 + wn * tt)
    else:
        s1 = -wn * (z - np.sqrt(z * z - 1))
        s2 = -wn * (z + np.sqrt(z * z - 1))
        r = 1 + (s2 * np.exp(s1 * tt) - s1 * np.exp(s2 * tt)) / (s1 - s2)
    return np.where(t > 0, r, 0.0)


def h_2tc(t, a, t1, t2):
    tt = np.clip(t, 0, None)
    return np.where(t > 0, 1 - a * np.exp(-tt / t1) - (1 - a) * np.exp(-tt / t2), 0.0)


def h_px4(t, P=1.8, I=0.4, D=0.2, kdv=1.0):
    # step response of (P s + I)/((1+D)s^2 + (P+kdv)s + I): partial fractions (real poles)
    a2, a1, a0 = 1 + D, P + kdv, I
    r = np.roots([a2, a1, a0])
    tt = np.clip(t, 0, None)
    out = np.ones_like(tt)
    for i, p in enumerate(r):
        q = r[1 - i]
        res = (P * p + I) / (a2 * (p - q) * p)
        out = out + np.real(res * np.exp(p * tt))
    return np.where(t > 0, out, 0.0)


def basis(tg, tch, du, L, h):
    out = np.zeros_like(tg)
    for t0, d in zip(tch, du):
        out += d * h(tg - t0 - L)
    return out


def lsq(x, y):
    A = np.column_stack([x, np.ones_like(x)])
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ c
    return c[0], c[1], float(np.sqrt(np.mean(r * r)))


def nelder_mead(f, x0, step, iters=300):
    n = len(x0)
    pts = [np.array(x0, float)] + [np.array(x0, float) + np.eye(n)[i] * step[i] for i in range(n)]
    vals = [f(p) for p in pts]
    for _ in range(iters):
        o = np.argsort(vals)
        pts = [pts[i] for i in o]
        vals = [vals[i] for i in o]
        c = np.mean(pts[:-1], axis=0)
        xr = c + (c - pts[-1])
        fr = f(xr)
        if fr < vals[0]:
            xe = c + 2 * (c - pts[-1])
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = c + 0.5 * (pts[-1] - c)
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0]] + [pts[0] + 0.5 * (p - pts[0]) for p in pts[1:]]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
        if np.max(np.abs(np.array(vals) - vals[0])) < 1e-9:
            break
    i = int(np.argmin(vals))
    return pts[i], vals[i]


# parameterisation: q -> (L, g); all positive params in log space
SPEC = {
    "FOPDT": (h_fo, [[np.log(0.5)], [np.log(2.0)], [np.log(6.0)]], lambda q: (np.exp(q[0]),)),
    "SOPDT": (
        h_so,
        [[np.log(w), z] for w in (0.5, 1.5, 4.0) for z in (0.4, 0.8, 1.3)],
        lambda q: (np.exp(q[0]), abs(q[1])),
    ),
    "2TC": (
        h_2tc,
        [
            [a, np.log(t1), np.log(t2)]
            for a in (0.4, 0.7)
            for t1 in (0.3, 1.0)
            for t2 in (5.0, 15.0)
        ],
        lambda q: (float(np.clip(q[0], 0, 1)), np.exp(q[1]), np.exp(q[2])),
    ),
    "PX4": (h_px4, [[]], lambda q: ()),
}


def fit(tg, yg, tch, du, model, w=None):
    h, starts, conv = SPEC[model]
    m = np.ones_like(tg, bool) if w is None else w

    def cost(q):
        L = abs(q[0])
        g = conv(q[1:])
        x = basis(tg, tch, du, L, lambda t: h(t, *g))
        return lsq(x[m], yg[m])[2]

    best = (np.inf, None)
    for s0 in starts:
        for L0 in (0.1, 0.5, 1.5):
            q0 = [L0] + list(s0)
            c = cost(q0)
            if c < best[0]:
                best = (c, q0)
    q, c = nelder_mead(cost, best[1], [0.2] + [0.3] * (len(best[1]) - 1), iters=400)
    L = abs(q[0])
    g = conv(q[1:])
    x = basis(tg, tch, du, L, lambda t: h(t, *g))
    K, b, rms = lsq(x[m], yg[m])
    return (rms, L, g, K, b)


def fmt(model, b):
    rms, L, g, K, bb = b
    if model == "FOPDT":
        p = f"tau={g[0]:.2f}s"
    elif model == "SOPDT":
        wn, z = g
        p = f"wn={wn:.2f}rad/s zeta={z:.2f}" + (
            f" (overshoot {100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)):.0f}%)" if z < 1 else ""
        )
    elif model == "2TC":
        p = f"a_fast={g[0]:.2f} t_fast={g[1]:.2f}s t_slow={g[2]:.1f}s"
    else:
        p = "fixed PX4 gains"
    return f"{model:6s} K={K:.3f} L={L:.2f}s {p}  rms={rms * 1000:.1f}mm/s"


if __name__ == "__main__":
    path, axis = sys.argv[1], sys.argv[2]
    src = sys.argv[3] if len(sys.argv) > 3 else "ekf"
    models = sys.argv[4].split(",") if len(sys.argv) > 4 else ["FOPDT", "SOPDT", "2TC", "PX4"]
    ts, u, tm, y, ch, sa, d = load(path, axis, src)
    tch, du = ts[ch], u[ch] - u[ch - 1]
    print(
        f"{path} axis={axis} src={src} changes at",
        np.round(tch, 2).tolist(),
        "du",
        np.round(du, 2).tolist(),
    )
    t_end = min(ts[-1], tm[-1])
    tg = np.arange(sa - 5, t_end, DT)
    yg = np.interp(tg, tm, y)
    # echo delay: when PX4's POSITION_TARGET_LOCAL_NED shows the change
    P = d["ptgt"]
    tp = P[:, 0] - float(d["start"])
    pc = {"n": 2, "e": 3}[axis]
    ed = []
    for t0, dd in zip(tch, du):
        k = np.where((tp > t0 - 0.5) & (np.abs(P[:, pc] - (np.interp(t0 + 0.01, ts, u))) < 1e-3))[0]
        if len(k):
            ed.append(tp[k[0]] - t0)
    print("echo lag of set-point changes [s] (20 Hz echo):", np.round(ed, 3).tolist())
    res = {}
    for model in models if WIN > 14 else []:
        b = fit(tg, yg, tch, du, model)
        res[model] = b
        print("WHOLE ", fmt(model, b), flush=True)
    # per-step fits: window [t_i - 1, t_i + 14.9], full input history superposed
    for model in models:
        rows = []
        for t0 in tch:
            w = (tg >= t0 - 1) & (tg < t0 + WIN)
            b = fit(tg, yg, tch, du, model, w)
            rows.append(b)
            print(f"  step@{t0:6.1f} ", fmt(model, b), flush=True)
        arr = lambda f: np.median([f(r) for r in rows])
        print(
            f"MEDIAN {model}: K={arr(lambda r: r[3]):.3f} L={arr(lambda r: r[1]):.2f} "
            + " ".join(
                f"p{i}={np.median([r[2][i] for r in rows]):.3f}" for i in range(len(rows[0][2]))
            )
            + f" rms={arr(lambda r: r[0]) * 1000:.1f}mm/s",
            flush=True,
        )
