"""Writes one window (30 exploratory roll-outs, or with `policy` 30 roll-outs of the policy after
one update) to /tmp/harness/window.txt and prints the NumPy reference's update on it twice
(different random features): eta, KL, ESS and the policy mean at 15 states. one_update_harness
runs the C++ learner's update on the same file. Usage: one_update_compare.py SEED [policy]"""
import os, sys, numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import npreps_reference as m
seed = int(sys.argv[1]); which = sys.argv[2] if len(sys.argv) > 2 else "explore"
rng = np.random.default_rng(seed)
pol = m.Policy()
batches = [m.rollouts(pol, 10, "uniform", rng) for _ in range(3)]
class A: pass
args = A(); args.L=500; args.eps=0.5; args.vbw=[0.5,3.0]; args.abw=10.0; args.lc=1e-2; args.pbw=[0.5,3.0]
args.noise_var=100.0; args.prior_var=900.0; args.wnorm="mean"; args.basis_ratio=0.0; args.fixed_features=False; args.seed=seed; args.dual="newton"
if which == "policy":  # one update, then a window of 30 roll-outs of the learned policy
    data = {k: np.concatenate([b[0][k] for b in batches]) for k in batches[0][0]}
    data["fit_a"] = data["draw"]
    s0s = np.concatenate([b[1] for b in batches])
    pol, _ = m.iterate(data, s0s, rng, args)
    batches = [m.rollouts(pol, 10, "uniform", rng) for _ in range(3)]
# reorder into roll-outs
rolls = []
for data, s0 in batches:
    ids = data["id"]
    for j in range(len(s0)):
        sel = np.nonzero(ids == j)[0]
        rolls.append(dict(s=data["s"][sel], a=data["a"][sel], d=data["draw"][sel], r=data["r"][sel], s2=data["s2"][sel]))
os.makedirs("/tmp/harness", exist_ok=True)
with open("/tmp/harness/window.txt", "w") as f:
    f.write(f"{len(rolls)}\n")
    for ro in rolls:
        T = len(ro["r"]); f.write(f"{T}\n")
        obs = np.vstack([ro["s"], ro["s2"][-1:]])
        assert np.allclose(ro["s"][1:], ro["s2"][:-1])
        for o in obs: f.write(f"{o[0]!r} {o[1]!r}\n")
        for t in range(T): f.write(f"{ro['a'][t]!r} {ro['d'][t]!r} {ro['r'][t]!r}\n")
data = {k: np.concatenate([ro[k] for ro in rolls]) for k in ("s", "a", "r", "s2", "d")}
data["fit_a"] = data["d"]
s0s = np.array([ro["s"][0] for ro in rolls])
res = []
# Two feature draws. (A third, seed 102, makes the reference's Newton refinement diverge on the
# exploratory window, eta -> inf: a weakness of this diagnostic script's solver, not pursued.)
for rep in range(2):
    pol2, info = m.iterate(data, s0s, np.random.default_rng(100 + rep), args)
    print("py  eta %.4f kl %.4f ess %.1f" % (info["eta"], info["kl"], info["ess"]))
    S = np.array([[th, v] for th in (-1.0, 0.0, 1.0, 2.0, 3.14) for v in (-4.0, 0.0, 4.0)])
    mu, var = pol2.mean_var(S)
    res.append(mu)
    print("py  means", " ".join("%7.2f" % x for x in mu))
