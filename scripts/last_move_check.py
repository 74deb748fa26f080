"""Offline check: does the team's previous move (one-hot, observer first) raise a clone's
agreement with the planner on held-out episodes? The same network is fitted twice (with and
without that input) on a cached team-planner sample file of ``subsearch train --bc-data``
(16 streams of 4 sonars), the last 10% of the time steps of every stream held out (later
episodes). Prints the agreement on the first 40,960 training samples and on the held-out
ones after every epoch.

Usage: ``python scripts/last_move_check.py DATA.npz CARD.json [EPOCHS]``, CARD the model
card whose ``network`` settings to use (e.g. a run's ``policy.json``). Not a test.
"""
import json
import math
import sys
import time

import numpy as np
import torch

from agents.networks import NetworkSettings, SearchActorCritic
from subsearch_env.multi import position_order

torch.manual_seed(0)
torch.set_num_threads(2)
K, SLOTS, NA = 4, 64, 9
z = np.load(sys.argv[1], allow_pickle=False)
obs = {k[4:]: z[k] for k in z.files if k.startswith("obs/")}
A, M = z["actions"], z["masks"]
n = len(A)
T = n // SLOTS
print({k: v.shape for k, v in obs.items()}, T, flush=True)
At = A.reshape(T, SLOTS)
first = obs["time"].reshape(T, SLOTS, -1)[..., 0] <= 1e-6  # the episode's first step
order = position_order(K)
prev = np.zeros((T, SLOTS, K, NA), dtype=np.float32)
for t in range(1, T):
    for s in range(SLOTS):
        if first[t, s]:
            continue
        b, k = divmod(s, K)
        team = At[t - 1, b * K:(b + 1) * K]
        prev[t, s, np.arange(K), team[order[k]]] = 1.0
obs["last_move"] = prev.reshape(n, K * NA)
print("first-step share", first.mean(), flush=True)
card = json.load(open(sys.argv[2]))
base = dict(card["network"]["settings"] if "settings" in card["network"] else card["network"])
cut = int(0.9 * T) * SLOTS
epochs = int(sys.argv[3]) if len(sys.argv) > 3 else 6

def run(with_prev):
    d = dict(base)
    if with_prev:
        d["vector_keys"] = list(d["vector_keys"]) + ["last_move"]
        d["vector_dims"] = list(d["vector_dims"]) + [K * NA]
    s = NetworkSettings.from_dict(d)
    keys = [k for k in obs if k != "last_move" or with_prev]
    net = SearchActorCritic(s)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    steps = epochs * math.ceil(cut / 1024)
    i = 0
    t0 = time.time()
    for e in range(epochs):
        perm = rng.permutation(cut)
        for st in range(0, cut, 1024):
            idx = np.sort(perm[st:st + 1024])
            for g in opt.param_groups:
                g["lr"] = 1e-3 * 0.5 * (1 + math.cos(math.pi * i / steps))
            i += 1
            ob = {k: torch.as_tensor(obs[k][idx]) for k in keys}
            lg = net.logits(ob).masked_fill(~torch.as_tensor(M[idx]), -1e8)
            loss = torch.nn.functional.cross_entropy(lg, torch.as_tensor(A[idx]))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            opt.step()
        with torch.no_grad():
            agree = []
            for lo, hi in ((0, 40960), (cut, n)):
                ok = 0
                for st in range(lo, hi, 4096):
                    idx = np.arange(st, min(st + 4096, hi))
                    ob = {k: torch.as_tensor(obs[k][idx]) for k in keys}
                    lg = net.logits(ob).masked_fill(~torch.as_tensor(M[idx]), -1e8)
                    ok += int((lg.argmax(-1) == torch.as_tensor(A[idx])).sum())
                agree.append(ok / (hi - lo))
        print(f"last_move={with_prev} epoch {e + 1}: train {agree[0]:.4f} held-out {agree[1]:.4f} "
              f"({time.time() - t0:.0f} s)", flush=True)

run(True)
run(False)
