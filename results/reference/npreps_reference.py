#!/usr/bin/python3
"""An independent, straightforward NumPy version of the RFF NP-REPS iteration on the pendulum
swing-up (Sec. 3.5), with fixed hand-picked hyper-parameters. Diagnostic only: written from the
paper's Sec. 2 and the issue's task text, not from the C++ code, to see whether a plain
implementation reaches the issue's reported -18.3 from `uniform` and what it depends on.

Needs python3-numpy and python3-scipy (Debian; not installed by deploy/setup.sh). The runs in
results/reference/ (README, "An independent reference"):
  /usr/bin/python3 npreps_reference.py --seed S --noise_var 100 --fit draws --wnorm mean \
      [--dual newton] [--fixed_features] [--basis_ratio 1e-3] [--extra_eval 1 2 3 4 5 6 7 8]
Hand-set values (defaults): V and embedding state bandwidths (0.5, 3) (theta on the (cos, sin)
chord, theta_dot), action bandwidth 10, l_C 0.01, policy bandwidths (0.5, 3), prior variance
900; L = 500 for each map, eps = 0.5, the paper's protocol (30 + 10 per iteration, window 30,
100 evaluation roll-outs of the stochastic policy from numpy's default_rng(eval_seed))."""
import argparse
import numpy as np
from scipy.optimize import minimize

DT, MAXT, GAMMA = 0.05, 30.0, 0.98
INERTIA = 10.0 * 0.25 / 3.0
GTORQUE = 9.81 * 0.5 * 10.0
FRICTION = 0.25


def wrap(th):
    return (th + 0.5 * np.pi) % (2 * np.pi) - 0.5 * np.pi


def reward(th, thd, a):
    t = wrap(th)
    return -10 * t * t - 0.1 * thd * thd - 1e-3 * a * a


def step(th, thd, a, rng, substeps=10):
    a = np.clip(a, -MAXT, MAXT)
    r = reward(th, thd, a)
    u = a + np.sqrt(1.0 / DT) * rng.standard_normal(np.shape(th))
    h = DT / substeps

    def acc(t, w):
        return (GTORQUE * np.sin(t) + u - FRICTION * w) / INERTIA

    t, w = th, thd
    for _ in range(substeps):
        k1t, k1w = w, acc(t, w)
        k2t, k2w = w + 0.5 * h * k1w, acc(t + 0.5 * h * k1t, w + 0.5 * h * k1w)
        k3t, k3w = w + 0.5 * h * k2w, acc(t + 0.5 * h * k2t, w + 0.5 * h * k2w)
        k4t, k4w = w + h * k3w, acc(t + h * k3t, w + h * k3w)
        t = t + h / 6 * (k1t + 2 * k2t + 2 * k3t + k4t)
        w = w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return wrap(t), w, r


class RFF:
    """z(x) = sqrt(2/L) cos(Omega x~ + b), x~ = (cos th, sin th)/b_th, thd/b_thd [, a/b_a]."""

    def __init__(self, L, bw, rng, with_action=False):
        d = 3 + (1 if with_action else 0)
        self.Om = rng.standard_normal((d, L))
        self.b = rng.uniform(0, 2 * np.pi, L)
        self.bw = bw
        self.L = L

    def __call__(self, S, A=None):
        cols = [np.cos(S[:, 0]) / self.bw[0], np.sin(S[:, 0]) / self.bw[0], S[:, 1] / self.bw[1]]
        if A is not None:
            cols.append(A[:, 0] / self.bw[2])
        X = np.stack(cols, axis=1)
        return np.sqrt(2.0 / self.L) * np.cos(X @ self.Om + self.b)


class Policy:
    def __init__(self, feat=None, W=None, Lchol=None, noise_var=900.0, explore_std=30.0):
        self.feat, self.W, self.Lchol, self.noise_var = feat, W, Lchol, noise_var
        self.explore_std = explore_std

    def mean_var(self, S):
        if self.feat is None:
            return np.zeros(len(S)), np.full(len(S), self.explore_std ** 2)
        P = self.feat(S)
        m = P @ self.W
        # S_n = (Lchol Lchol^T)^{-1}: phi^T S_n phi = |Lchol^{-1} phi|^2
        from scipy.linalg import solve_triangular
        v = solve_triangular(self.Lchol, P.T, lower=True)
        return m, np.sum(v * v, axis=0) + self.noise_var

    def draw(self, S, rng):
        m, v = self.mean_var(S)
        return m + np.sqrt(v) * rng.standard_normal(len(S))


def rollouts(policy, n, init, rng, max_steps=2000):
    """n roll-outs in parallel; each ends with probability 1-gamma after every step."""
    th = rng.uniform(-0.5 * np.pi, 1.5 * np.pi, n) if init == "uniform" else np.full(n, np.pi)
    thd = np.zeros(n)
    alive = np.ones(n, bool)
    out = {k: [] for k in ("s", "a", "r", "s2", "draw", "id")}
    s0 = np.stack([th, thd], 1)
    t = 0
    while alive.any() and t < max_steps:
        idx = np.nonzero(alive)[0]
        S = np.stack([th[idx], thd[idx]], 1)
        d = policy.draw(S, rng)
        a = np.clip(d, -MAXT, MAXT)
        nth, nthd, r = step(th[idx], thd[idx], a, rng)
        out["s"].append(S)
        out["a"].append(a)
        out["draw"].append(d)
        out["r"].append(r)
        out["s2"].append(np.stack([nth, nthd], 1))
        out["id"].append(idx)
        th[idx], thd[idx] = nth, nthd
        alive[idx] = rng.uniform(size=len(idx)) < GAMMA
        t += 1
    cat = {k: np.concatenate(v) for k, v in out.items()}
    return cat, s0


def solve_dual(D, r, eps, newton=False):
    n, L = D.shape

    def g(x):
        eta = np.exp(x[0])
        al = x[1:]
        delta = r + D @ al
        m = delta.max()
        e = np.exp((delta - m) / eta)
        se = e.sum()
        lme = m / eta + np.log(se / n)
        val = eta * eps + eta * lme
        w = e / se
        ga = D.T @ w
        geta = eps + lme - (w @ delta) / eta
        return val, np.concatenate([[geta * eta], ga])

    x0 = np.concatenate([[np.log(max(1.0, np.std(r)))], np.zeros(L)])
    res = minimize(g, x0, jac=True, method="L-BFGS-B", options={"maxiter": 3000, "gtol": 1e-8})
    eta, al = np.exp(res.x[0]), res.x[1:]
    if newton:  # refine to convergence: Newton on alpha, 1-D on eta, in D's range
        from scipy.optimize import minimize_scalar
        # D's numerical range
        ev, U = np.linalg.eigh(D.T @ D)
        keep = ev > 1e-10 * ev.max()
        Dr = D @ U[:, keep]
        a = U[:, keep].T @ al
        def parts(eta, a):
            delta = r + Dr @ a
            m = delta.max(); e = np.exp((delta - m) / eta); w = e / e.sum()
            return delta, w, eta * eps + m + eta * np.log(e.sum() / n)
        for it in range(200):
            f1 = lambda le: parts(np.exp(le), a)[2]
            try:
                res1 = minimize_scalar(f1, bracket=(np.log(eta) - 1, np.log(eta) + 1))
            except UnboundLocalError:  # a scipy 1.10 Brent corner case; bounded search instead
                res1 = minimize_scalar(f1, bounds=(np.log(eta) - 3, np.log(eta) + 3), method="bounded")
            eta = np.exp(res1.x)
            for _ in range(4):
                delta, w, f0 = parts(eta, a)
                gr = Dr.T @ w
                Dc = Dr - w @ Dr
                H = (Dc.T * w) @ Dc / eta + 1e-12 * np.eye(Dr.shape[1])
                step = -np.linalg.solve(H, gr)
                t = 1.0
                while parts(eta, a + t * step)[2] > f0 + 1e-4 * t * gr @ step and t > 1e-8:
                    t *= 0.5
                a = a + t * step
            if np.linalg.norm(Dr.T @ parts(eta, a)[1]) < 1e-9:
                break
        al = U[:, keep] @ a
        res.fun = parts(eta, a)[2]
    delta = r + D @ al
    w = np.exp((delta - delta.max()) / eta)
    wb = w / w.sum()
    kl = np.sum(wb * np.log(np.maximum(n * wb, 1e-300)))
    return eta, al, w, kl


def iterate(data, s0s, rng, args):
    S, A, R, S2 = data["s"], data["fit_a"], data["r"], data["s2"]
    n = len(R)
    frng = np.random.default_rng(args.seed + 1000) if args.fixed_features else rng
    fv = RFF(args.L, args.vbw, frng)
    fe = RFF(args.L, args.vbw + [args.abw], frng, with_action=True)
    Z, Z2, Mu1 = fv(S), fv(S2), fv(s0s).mean(0)
    Psi = fe(S, data["a"][:, None])
    C = Psi.T @ Psi + args.lc * np.eye(args.L)
    B = np.linalg.solve(C, Psi.T @ Z2)  # ridge regression psi -> z(s')
    Zhat = Psi @ B
    D = GAMMA * Zhat + (1 - GAMMA) * Mu1 - Z
    if args.basis_ratio > 0:  # V in the principal components of its features (as the C++ learner)
        Zall = np.concatenate([Z, Z2, fv(s0s)])
        mu = Zall.mean(0)
        C = Zall.T @ Zall - len(Zall) * np.outer(mu, mu)
        ev, U = np.linalg.eigh(C)
        keep = ev >= args.basis_ratio * ev.max()
        D = D @ U[:, keep]
    eta, al, w, kl = solve_dual(D, R, args.eps, args.dual == "newton")
    ess = w.sum() ** 2 / (w * w).sum()
    # policy: weighted Bayesian linear regression (Eq. 15), w normalised to max 1
    fp = RFF(args.L, args.pbw, frng)
    P = fp(S)
    beta, alpha = 1.0 / args.noise_var, 1.0 / args.prior_var
    if args.wnorm == "mean":
        w = w / w.mean()
    prec = beta * (P.T * w) @ P + alpha * np.eye(args.L)
    Lc = np.linalg.cholesky(prec)
    Wt = np.linalg.solve(prec, beta * (P.T * w) @ A)
    return Policy(fp, Wt, Lc, args.noise_var), dict(eta=eta, kl=kl, ess=ess, n=n)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--init", default="uniform")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--eval_seed", type=int, default=12345)
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--L", type=int, default=500)
    p.add_argument("--eps", type=float, default=0.5)
    p.add_argument("--vbw", type=float, nargs=2, default=[0.5, 3.0])
    p.add_argument("--abw", type=float, default=10.0)
    p.add_argument("--lc", type=float, default=1e-2)
    p.add_argument("--pbw", type=float, nargs=2, default=[0.5, 3.0])
    p.add_argument("--noise_var", type=float, default=1.0)
    p.add_argument("--prior_var", type=float, default=900.0)
    p.add_argument("--fit", default="clipped", choices=["clipped", "draws"])
    p.add_argument("--fixed_features", action="store_true",
                   help="the same random features at every iteration (as the C++ learner)")
    p.add_argument("--basis_ratio", type=float, default=0.0)
    p.add_argument("--wnorm", default="max", choices=["max", "mean"])
    p.add_argument("--dual", default="lbfgs", choices=["lbfgs", "newton"],
                   help="lbfgs: 3000 L-BFGS iterations (not converged); newton: then to convergence")
    p.add_argument("--extra_eval", type=int, nargs="*", default=[])
    p.add_argument("--eval_rollouts", type=int, default=100)
    args = p.parse_args()
    args.vbw, args.pbw = list(args.vbw), list(args.pbw)
    rng = np.random.default_rng(args.seed)
    pol = Policy()
    window = []
    batches = [rollouts(pol, 10, args.init, rng) for _ in range(3)]
    for it in range(1, args.iterations + 1):
        for b in batches:
            window.append(b)
        window = window[-3:]  # the newest 30 roll-outs
        data = {k: np.concatenate([b[0][k] for b in window]) for k in window[0][0]}
        data["fit_a"] = data["a"] if args.fit == "clipped" else data["draw"]
        s0s = np.concatenate([b[1] for b in window])
        pol, info = iterate(data, s0s, rng, args)
        ev, _ = rollouts(pol, args.eval_rollouts, args.init, np.random.default_rng(args.eval_seed))
        evm, evv = pol.mean_var(ev["s"])
        print(f"it {it:2d} n {info['n']:5d} eval {ev['r'].mean():8.2f} eta {info['eta']:8.3g} "
              f"kl {info['kl']:.3f} ess {info['ess']:7.1f} noise_sd {np.sqrt(evv).mean():6.2f}",
              flush=True)
        batches = [rollouts(pol, 10, args.init, rng)]
    for es in args.extra_eval:
        ev, _ = rollouts(pol, args.eval_rollouts, args.init, np.random.default_rng(es))
        print(f"final policy, eval seed {es}: {ev['r'].mean():.2f}", flush=True)


if __name__ == "__main__":
    main()
