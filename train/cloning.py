"""The behaviour-cloning warm start of ``subsearch train`` (``--bc-steps``): the teacher's
play (greedy, a pattern or the team planner) and its cache, the clone's fit on it, and the
DAgger rounds in which the clone plays and the teacher takes over. ``a`` is always the run's
:class:`train.ppo.Args`; :func:`behaviour_clone` is what :func:`train.ppo.train` calls.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from train.play import (
    TRAIN_SEED_BASE,
    RunArgs,
    batch_env,
    network_moves,
    use_threads,
    validate,
    validation_seeds,
)

PLANNER_SETTINGS = {"bc_planner_rounds": "rounds", "bc_planner_replan": "replan_every"}
"""The planner's own settings among the :class:`train.ppo.Args` fields (0: the planner's
default) and the ``PlannerPolicy`` argument each one sets."""

BC_SEED_TAG = 0xBC


def bc_seed(seed: int) -> int:
    """The seed of the first behaviour-cloning stream (training range, a stream of its own)."""
    return TRAIN_SEED_BASE + int(np.random.SeedSequence([int(seed), BC_SEED_TAG])
                                 .generate_state(1)[0] & 0x7FFFFFFF)


def discounted_returns(R: np.ndarray, D: np.ndarray, gamma: float) -> np.ndarray:
    """(T, slots) discounted returns-to-go of rewards ``R`` with episode ends ``D`` (a
    return stops at its episode's end; one cut by the end of the data is bootstrapped
    with 0)."""
    G = np.zeros(R.shape)
    acc = np.zeros(R.shape[1:])
    for t in range(len(R) - 1, -1, -1):
        acc = R[t] + gamma * acc * ~D[t]
        G[t] = acc
    return G


def teacher_actions(policy, obs: dict[str, np.ndarray], b: int, K: int) -> list[int]:
    """The K actions of ``policy`` for environment (team) ``b`` of a batch's ``obs``, one
    per slot: K = 1 its Gymnasium observation, K > 1 the team's (the joint plan)."""
    if K == 1:
        return [policy.act({k: v[b] for k, v in obs.items()}, None)]
    names = [f"sonar_{k}" for k in range(K)]
    acts = policy.act({n: {k: v[b * K + j] for k, v in obs.items()}
                       for j, n in enumerate(names)}, None)
    return [acts[n] for n in names]


class TeacherData(NamedTuple):
    """The teacher's samples, one row per agent step."""

    obs: dict[str, np.ndarray]
    """Every agent's observation."""
    actions: np.ndarray
    """(n,) the teacher's actions (K > 1: the team's joint plan)."""
    masks: np.ndarray
    """(n, n_actions) the action masks."""
    returns: np.ndarray
    """(n,) float32 discounted returns of the teacher's play."""
    move_values: np.ndarray | None = None
    """(n, n_actions) float32 the planner's value of each first move
    (``PlannerPolicy.move_values``), recorded for ``--bc-soft-labels``; None otherwise."""


def teacher_rollouts(a: RunArgs, n_steps: int) -> TeacherData:
    """Play the teacher ``a.bc_policy`` (default greedy, :mod:`agents.greedy`) for about
    ``n_steps`` agent steps on ``a.num_envs`` training streams (teams when K > 1; seeds in
    the training range, a stream of their own), in the env PPO trains on: the observations
    of every agent, the teacher's actions (K > 1: the team's joint plan, e.g. greedy's
    assignment), the action masks and the discounted returns (``a.gamma``; an episode cut by
    the end of the data is bootstrapped with 0), and with ``a.bc_soft_labels`` the
    planner's values of every move. With ``a.bc_workers`` > 1 the streams are
    played in that many processes, a contiguous share each, and joined in stream order:
    the same data as one process. A worker hands its share over in ``.npy`` files that this
    process maps, not through the pipe (a pickled share would be held twice on each side:
    GBs for the team planner's data)."""
    T = max(1, math.ceil(n_steps / (a.num_envs * a.sonars)))
    shares = [s.tolist() for s in np.array_split(np.arange(a.num_envs), a.bc_workers)]
    if len(shares) == 1:
        Obs, play = _teacher_play(a, T, shares[0])
    else:
        import multiprocessing
        import tempfile
        from concurrent.futures import ProcessPoolExecutor

        n = len(shares)
        with tempfile.TemporaryDirectory(prefix="subsearch-teacher-") as tmp:
            # spawn: a fresh interpreter, no copy of this process's torch and numba pools
            with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
                dirs = [os.path.join(tmp, str(i)) for i in range(n)]
                dirs = list(pool.map(_teacher_play, [a] * n, [T] * n, shares, dirs))
            Obs, play = _join_shares(dirs)
    G = discounted_returns(play["rewards"], play["ends"], a.gamma)
    n = play["actions"].size  # T x slots
    flat = {k: v.reshape(n, *v.shape[2:]) for k, v in Obs.items()}
    values = play.get("move_values")
    return TeacherData(flat, play["actions"].reshape(n), play["masks"].reshape(n, -1),
                       G.reshape(n).astype(np.float32),
                       None if values is None else values.reshape(n, -1))


def _grown(v: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """``v`` with the rows of ``extra`` appended. In place where ``v`` is all of an array
    that owns its buffer, or a contiguous view of all of one (``np.load``'s arrays are):
    that buffer is resized (``ndarray.resize``; for GBs the C library remaps the pages
    instead of copying them), so the teacher's data is not held twice while a DAgger round
    joins it. ``v`` and any other view of that buffer are invalid afterwards: use only the
    array returned. Otherwise a new array (``np.concatenate``)."""
    root = v
    while isinstance(root.base, np.ndarray):
        root = root.base
    if (root.base is None and root.flags.owndata and root.flags.c_contiguous
            and v.flags.c_contiguous and root.size == v.size and root.dtype == v.dtype
            and v.dtype == extra.dtype and root.ctypes.data == v.ctypes.data):
        n, row = len(v), v.shape[1:]
        root.resize(((n + len(extra)) * math.prod(row),), refcheck=False)
        out = root.reshape(n + len(extra), *row)
        out[n:] = extra
        return out
    return np.concatenate([v, extra])


def _save_share(out: str, Obs: dict[str, np.ndarray], play: dict[str, np.ndarray]) -> str:
    """A worker's share of the teacher's play (observations, and the other arrays by name)
    as ``.npy`` files in the new folder ``out``."""
    os.makedirs(out)
    for k, v in Obs.items():
        np.save(os.path.join(out, f"obs.{k}.npy"), v)
    for name, v in play.items():
        np.save(os.path.join(out, f"play.{name}.npy"), v)
    return out


def _join_shares(dirs: list[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """:func:`_save_share`'s folders joined along the slot axis (axis 1), in their order:
    the observations and the other arrays, by name. Each file is memory-mapped and copied into the
    joined array, then unmapped, one at a time: the shares' pages are never all mapped
    beside the joined arrays."""
    def join(name: str) -> np.ndarray:
        parts = [np.load(os.path.join(d, name), mmap_mode="r") for d in dirs]  # nothing read
        out = np.empty((parts[0].shape[0], sum(p.shape[1] for p in parts), *parts[0].shape[2:]),
                       dtype=parts[0].dtype)
        start = 0
        for i in range(len(parts)):
            share, parts[i] = parts[i], None
            out[:, start : start + share.shape[1]] = share
            start += share.shape[1]
            del share  # unmapped
        return out

    files = sorted(os.listdir(dirs[0]))
    return tuple({f[len(prefix):-4]: join(f) for f in files if f.startswith(prefix)}
                 for prefix in ("obs.", "play."))


def _teacher_play(a: RunArgs, T: int, streams: list[int], out: str | None = None):
    """``T`` steps of the teacher on the training streams ``streams`` (indices among
    ``a.num_envs``): observations (T, slots, ...), and by name the actions, masks, rewards
    and episode ends (T, slots), slots in stream order, and with ``a.bc_soft_labels`` the
    planner's ``move_values`` (T, slots, n_actions). ``out``: in a worker process of its
    own, which first takes ``a.threads`` and writes the arrays to that folder
    (:func:`_save_share`), returning its path."""
    from agents import EnvSpec, make_policy

    if out is not None:  # a new process starts with the libraries' defaults
        use_threads(a.threads)
    base = bc_seed(a.seed)
    K = a.sonars
    # stream b: seed base + b K, as the adapter's own seed(base) numbers them
    env, obs, mask, step = batch_env(a, [base + b * K for b in streams])
    n_actions = mask.shape[1]
    spec = EnvSpec.of(env)
    teams = len(streams)
    policies = [make_policy(a.bc_policy, env=env, spec=spec, index=b, **teacher_kwargs(a))
                for b in range(teams)]
    slots = teams * K
    Obs = {k: np.empty((T, *v.shape), dtype=np.float32) for k, v in obs.items()}
    A = np.empty((T, slots), dtype=np.int64)
    M = np.empty((T, slots, n_actions), dtype=bool)
    R = np.empty((T, slots))
    D = np.empty((T, slots), dtype=bool)
    play = {"actions": A, "masks": M, "rewards": R, "ends": D}
    if a.bc_soft_labels:
        V = play["move_values"] = np.empty((T, slots, n_actions), dtype=np.float32)
    for t in range(T):
        for k in Obs:
            Obs[k][t] = obs[k]
        M[t] = mask
        for b in range(teams):
            A[t, b * K : (b + 1) * K] = teacher_actions(policies[b], obs, b, K)
            if a.bc_soft_labels:
                V[t, b * K : (b + 1) * K] = policies[b].move_values
        obs, mask, R[t], D[t], _ = step(A[t])
        for b in np.flatnonzero(D[t][::K]):
            policies[b].reset()
    env.close()
    if out is not None:
        return _save_share(out, Obs, play)
    return Obs, play


def _planner_settings(a: RunArgs) -> dict[str, int]:
    """The :data:`PLANNER_SETTINGS` fields of ``a`` that differ from the default (0)."""
    return {name: getattr(a, name) for name in PLANNER_SETTINGS if getattr(a, name)}


def teacher_kwargs(a: RunArgs) -> dict[str, Any]:
    """The teacher's own settings beyond its name (``make_policy``'s kwargs)."""
    return {PLANNER_SETTINGS[name]: v for name, v in _planner_settings(a).items()}


def _teacher_key(a: RunArgs) -> dict[str, Any]:
    """What the teacher's data depends on (a cache written for other settings is refused),
    and for the planner its version (:data:`agents.planner.PLANNER_VERSION`)."""
    keys = ("scenario", "set", "sonars", "reward_mode", "seed", "num_envs", "gamma",
            "bc_steps", "bc_policy")
    key = {k: getattr(a, k) for k in keys}
    if a.bc_policy == "planner":
        from agents.planner import PLANNER_VERSION

        key["planner_version"] = PLANNER_VERSION
    key.update(_planner_settings(a))  # (absent at the default: older caches keep their key)
    return key


def teacher_data(a: RunArgs):
    """:func:`teacher_rollouts` of ``a.bc_steps`` steps, or, with ``a.bc_data``, the same
    data read from that ``.npz`` file (written atomically the first time). The file is
    plain arrays, loaded without pickle, and must have been written for the same
    :func:`_teacher_key` settings (and hold the planner's values for ``--bc-soft-labels``,
    which a cache written without them does not)."""
    path = Path(a.bc_data) if a.bc_data else None
    key = json.dumps(_teacher_key(a), sort_keys=True)
    if path is not None and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                raise ValueError(f"bc_data={str(path)!r} was written for other settings: "
                                 f"{z['key']} (these: {key})")
            if a.bc_soft_labels and "move_values" not in z.files:
                raise ValueError(f"bc_data={str(path)!r} holds no planner values: it was "
                                 "written without bc_soft_labels, which is "
                                 f"{a.bc_soft_labels!r} here (use another file)")
            obs = {k[4:]: z[k] for k in z.files if k.startswith("obs/")}
            return TeacherData(obs, z["actions"], z["masks"], z["returns"],
                               z["move_values"] if a.bc_soft_labels else None)
    data = teacher_rollouts(a, a.bc_steps)
    if path is not None:
        tmp = path.with_name(f".{path.name}.tmp.npz")
        extra = {} if data.move_values is None else {"move_values": data.move_values}
        np.savez(tmp, key=np.array(key), actions=data.actions, masks=data.masks,
                 returns=data.returns, **extra, **{f"obs/{k}": v for k, v in data.obs.items()})
        os.replace(tmp, path)
    return data


DAGGER_SEED_TAG = 0xDA66E


def dagger_starts(a: RunArgs, round_: int, horizon: int) -> tuple[list[int], np.ndarray]:
    """The seeds (training range, a stream of their own per round) and the switch steps
    (uniform in [f * horizon, horizon), f = ``a.dagger_switch_from``) of the
    ``a.dagger_episodes`` episodes of DAgger round ``round_``."""
    ss = np.random.SeedSequence([int(a.seed), DAGGER_SEED_TAG, int(round_)])
    base = TRAIN_SEED_BASE + int(ss.generate_state(1)[0] & 0x7FFFFFFF)
    u = np.random.default_rng(ss).random(a.dagger_episodes)
    f = float(a.dagger_switch_from)  # f = 0 gives u * horizon to the bit, as before
    return ([base + i for i in range(a.dagger_episodes)],
            np.minimum(f * horizon + u * (1.0 - f) * horizon, horizon - 1).astype(np.int64))


def dagger_rollouts(net, a: RunArgs, round_: int) -> TeacherData:
    """DAgger's data for round ``round_`` (a student roll-in, a teacher roll-out): the first
    episode of each of ``a.dagger_episodes`` new training streams (a stream of their own per
    round), ``a.num_envs`` at a time. In each, ``net`` (a
    :class:`~agents.networks.SearchActorCritic`, deterministic, its team's moves decoded by
    ``a.decoding``) plays up to a switch step drawn uniformly from
    [``a.dagger_switch_from`` * horizon, horizon); there the teacher
    ``a.bc_policy`` takes over (its ``reset()``: a policy that keeps a plan, the planner,
    plans again from the state the student left) and plays to the episode's end. The
    teacher's steps are the samples, as in :func:`teacher_rollouts` (observations, actions,
    masks, discounted returns, and with ``a.bc_soft_labels`` the planner's values)."""
    import torch

    from agents import EnvSpec, make_policy

    K = a.sonars
    student = network_moves(net, a.decoding, K)  # the policy as it will play
    seeds, _ = dagger_starts(a, round_, 1)
    switches = None  # every round's switch steps, once the env gives the horizon
    parts: list[tuple] = []
    for first in range(0, a.dagger_episodes, a.num_envs):
        n = min(a.num_envs, a.dagger_episodes - first)
        env, obs, mask, step = batch_env(a, seeds[first : first + n])
        spec = EnvSpec.of(env)
        if switches is None:
            switches = dagger_starts(a, round_, spec.horizon_steps)[1]
        switch = switches[first : first + n]
        teachers = [make_policy(a.bc_policy, env=env, spec=spec, index=b, **teacher_kwargs(a))
                    for b in range(n)]
        live = np.ones(n, dtype=bool)
        rows: list[tuple] = []
        t = 0
        values = np.zeros((n * K, mask.shape[1]), dtype=np.float32)
        while live.any():
            with torch.no_grad():
                acts = student(obs, mask)
            teach = live & (t >= switch)
            for b in np.flatnonzero(teach):
                if t == switch[b]:
                    teachers[b].reset()  # take over from here
                acts[b * K : (b + 1) * K] = teacher_actions(teachers[b], obs, b, K)
                if a.bc_soft_labels:
                    values[b * K : (b + 1) * K] = teachers[b].move_values
            sel = np.repeat(teach, K)
            rows.append(({k: v[sel] for k, v in obs.items()}, acts[sel], mask[sel], sel,
                         values[sel]))
            obs, mask, r, done, _ = step(acts)
            rows[-1] += (r, done)
            live &= ~done[::K]
            t += 1
        env.close()
        G = discounted_returns(np.stack([row[5] for row in rows]),
                               np.stack([row[6] for row in rows]), a.gamma)
        parts += [(row[0], row[1], row[2], G[i][row[3]], row[4]) for i, row in enumerate(rows)]
    obs = {k: np.concatenate([p[0][k] for p in parts]).astype(np.float32) for k in parts[0][0]}
    return TeacherData(obs, np.concatenate([p[1] for p in parts]).astype(np.int64),
                       np.concatenate([p[2] for p in parts]).astype(bool),
                       np.concatenate([p[3] for p in parts]).astype(np.float32),
                       np.concatenate([p[4] for p in parts]) if a.bc_soft_labels else None)


def behaviour_clone(model, a: RunArgs, log=None) -> dict[str, Any]:
    """Warm start: fit ``model``'s policy to the teacher's actions (cross-entropy) and its
    value to the teacher's discounted returns (MSE, weight ``a.vf_coef``) on
    :func:`teacher_data` (``a.bc_steps`` steps), ``a.bc_epochs`` passes in minibatches of
    ``a.batch_size``, with the model's own Adam at ``a.bc_learning_rate``; then
    ``a.dagger_rounds`` rounds of DAgger (:func:`dagger_rollouts` added to the data, then
    ``a.dagger_epochs`` passes over all of it). PPO then starts from this policy (an actor
    that acts like the teacher and a critic that knows what the teacher's states are worth,
    so the first PPO updates do not wreck the actor). Returns the last epoch's losses and
    the agreement with the teacher."""
    from agents.ppo import _sb3_network

    data = teacher_data(a)
    rng = np.random.default_rng(a.seed)
    stats = _fit_to_teacher(model, a, data, a.bc_epochs, a.bc_learning_rate, rng, log,
                            "behaviour cloning")
    stats["bc/samples"] = float(len(data.actions))
    history = []
    for r in range(a.dagger_rounds):
        if a.eval_every:  # the clone before this round (PPO's start validates the last)
            res = validate(_sb3_network(model), a, validation_seeds(a.seed, a.eval_episodes))
            history.append(res["success_rate"])
            if log is not None:
                log(f"validation before DAgger round {r + 1}: {res}")
        new = dagger_rollouts(_sb3_network(model), a, r)
        if log is not None:
            log(f"DAgger round {r + 1}/{a.dagger_rounds}: {len(new.actions)} teacher samples "
                "from the clone's states")
        data = TeacherData({k: _grown(v, new.obs[k]) for k, v in data.obs.items()},
                           *(None if x is None else _grown(x, y)
                             for x, y in zip(data[1:], new[1:], strict=True)))
        stats = {**_fit_to_teacher(model, a, data, a.dagger_epochs,
                                   a.dagger_learning_rate or a.bc_learning_rate, rng, log,
                                   f"DAgger round {r + 1}"),
                 "bc/samples": stats["bc/samples"],
                 "bc/dagger_samples": float(len(data.actions)) - stats["bc/samples"]}
    if history:
        stats["bc/validation_before_rounds"] = history
    return stats


def augmentations(a: RunArgs, obs: dict[str, np.ndarray], masks: np.ndarray) -> list:
    """The symmetries the clone's fit draws from (``a.bc_augment``): [] for 'none'; the
    eight of the square grid for 'dihedral' (ValueError if the grid is not square or the
    actions are not the 9 moves)."""
    if a.bc_augment == "none":
        return []
    from agents.symmetry import dihedral
    from subsearch_env.grid import MOVES

    if masks.shape[-1] != len(MOVES):
        raise ValueError(f"bc_augment={a.bc_augment!r} relabels the {len(MOVES)} moves; "
                         f"these samples have {masks.shape[-1]} actions (action_mode='cell'?)")
    return dihedral(obs["belief"].shape[-1])


def _fit_to_teacher(model, a: RunArgs, data, epochs: int, lr: float, rng, log,
                    what: str) -> dict[str, float]:
    """``epochs`` passes of the cross-entropy + value fit over ``data``
    (:class:`TeacherData`; with ``a.bc_soft_labels`` the cross-entropy to the
    :func:`soft_labels` of its planner values, else to its actions) in shuffled
    minibatches, the learning rate starting at ``lr`` and following
    ``a.bc_schedule`` (left at ``lr`` after), each minibatch under a random symmetry of
    the grid with ``a.bc_augment`` (:mod:`agents.symmetry`), torch on ``a.bc_threads``
    threads; the last epoch's mean losses and agreement (of each minibatch before its
    update)."""
    import torch

    from agents.networks import set_symmetrise

    obs, actions, masks, returns, values = data
    # the soft labels of every sample, once for the whole fit (each row is its own softmax)
    targets = soft_labels(values, masks, a.bc_soft_labels) if a.bc_soft_labels else None
    n = len(actions)
    symmetries = augmentations(a, obs, masks)
    policy = model.policy
    maskable = a.algo == "maskable"
    stats: dict[str, float] = {}
    per_epoch = -(-n // a.batch_size)
    total = epochs * per_epoch
    threads = torch.get_num_threads()
    if a.bc_threads:
        torch.set_num_threads(a.bc_threads)
    for g in policy.optimizer.param_groups:
        g["lr"] = lr
    policy.set_training_mode(True)
    set_symmetrise(policy, False)  # a dihedral network: its one frame, under the symmetries
    try:
        for epoch in range(epochs):
            order = rng.permutation(n)
            tot = {"bc/policy_loss": 0.0, "bc/value_loss": 0.0, "bc/agreement": 0.0}
            for b, start in enumerate(range(0, n, a.batch_size)):
                if a.bc_schedule == "cosine":
                    done = (epoch * per_epoch + b) / total
                    for g in policy.optimizer.param_groups:
                        g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * done))
                idx = order[start : start + a.batch_size]
                ob, act, mask = {k: v[idx] for k, v in obs.items()}, actions[idx], masks[idx]
                target = None if targets is None else targets[idx]
                if symmetries:
                    sym = symmetries[int(rng.integers(len(symmetries)))]
                    ob, act, mask = sym.observations(ob), sym.actions(act), sym.masks(mask)
                    target = None if target is None else sym.masks(target)
                ob = {k: torch.as_tensor(v) for k, v in ob.items()}
                act = torch.as_tensor(act)
                value, log_lik, choice = _policy_outputs(
                    policy, ob, act if target is None else torch.as_tensor(target),
                    mask if maskable else None)
                pi_loss = -log_lik.mean()
                v_loss = torch.nn.functional.mse_loss(value.flatten(),
                                                      torch.as_tensor(returns[idx]))
                loss = pi_loss + a.vf_coef * v_loss
                policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), a.max_grad_norm)
                policy.optimizer.step()
                w = len(idx) / n
                tot["bc/policy_loss"] += w * float(pi_loss.detach())
                tot["bc/value_loss"] += w * float(v_loss.detach())
                tot["bc/agreement"] += w * float((choice == act).float().mean())
            stats = tot
            if log is not None:
                log(f"{what} epoch {epoch + 1}/{epochs}: "
                    + ", ".join(f"{k[3:]} {v:.4f}" for k, v in tot.items()))
    finally:
        policy.set_training_mode(False)
        set_symmetrise(policy, True)
        for g in policy.optimizer.param_groups:
            g["lr"] = lr
        torch.set_num_threads(threads)
    return stats


def _policy_outputs(policy, ob, label, masks):
    """One forward pass of an SB3 (Maskable)ActorCriticPolicy: the values, the log-likelihood
    of ``label`` and the most likely action (what ``evaluate_actions`` and a second
    ``get_distribution`` pass would give; ``masks`` None for plain PPO). ``label``: (N,)
    actions, or (N, n_actions) soft labels, whose log-likelihood is the sum of each
    action's log-probability weighted by its label (minus the cross-entropy)."""
    import torch

    features = policy.extract_features(ob)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        latent_pi = policy.mlp_extractor.forward_actor(features[0])
        latent_vf = policy.mlp_extractor.forward_critic(features[1])
    dist = policy._get_action_dist_from_latent(latent_pi)
    if masks is not None:
        dist.apply_masking(masks)
    log_probs = dist.distribution.logits  # normalised (a masked move: about -1e8)
    with torch.no_grad():
        choice = log_probs.argmax(-1)
    log_lik = (label * log_probs).sum(-1) if label.dim() == 2 else dist.log_prob(label)
    return policy.value_net(latent_vf), log_lik, choice


def soft_labels(values: np.ndarray, masks: np.ndarray, temperature: float) -> np.ndarray:
    """(n, n_actions) float32 targets of ``--bc-soft-labels``: each row the softmax of the
    planner's ``values`` / ``temperature`` over the allowed moves with a value (a move its
    beam dropped, -inf, or masked gets 0). Moves of equal value share the row equally; as
    the temperature falls, the row tends to them alone."""
    v = np.where(masks & np.isfinite(values), values.astype(np.float64), -np.inf)
    top = v.max(1, keepdims=True)
    if not np.isfinite(top).all():
        bad = int(np.flatnonzero(~np.isfinite(top[:, 0]))[0])
        raise ValueError(f"move_values row {bad} has no allowed move with a value "
                         f"(values {values[bad].tolist()}, mask {masks[bad].tolist()})")
    z = np.exp((v - top) / temperature)
    return (z / z.sum(1, keepdims=True)).astype(np.float32)


def init_from(model, path: str) -> list[str]:
    """Copy the parameters of the safe policy at ``path`` into ``model``'s SB3 policy (see
    ``Args.init_policy``); returns the names copied with a widened input (the first feature
    layer of a team policy started from a single-sonar one). Other shape mismatches raise
    ValueError."""
    import torch

    from agents.ppo import load_network

    src_net, _ = load_network(path)
    src = src_net.state_dict()
    s_old, s_new = src_net.settings, model.policy.features_extractor.net.settings
    widened = []
    with torch.no_grad():
        for name, t in model.policy.state_dict(keep_vars=True).items():
            key = name[3:] if name.startswith(("pi_features_extractor.",
                                               "vf_features_extractor.")) else name
            if key not in src:
                raise ValueError(f"--init-policy {path!r}: no parameter {key!r}")
            v = src[key]
            if v.shape == t.shape:
                t.copy_(v)
                continue
            extra = 2 * (s_new.n_positions - s_old.n_positions)
            if key != "features_extractor.net.head.0.weight" or v.shape[0] != t.shape[0] \
                    or t.shape[1] - v.shape[1] != extra or extra <= 0:
                raise ValueError(f"--init-policy {path!r}: {key!r} has shape "
                                 f"{tuple(v.shape)}, this network {tuple(t.shape)}")
            # columns: local view, coarse view, own position (2), then the offsets of the
            # other sonars (the new ones: zero), then the vector keys
            n_vec = 2 + sum(s_old.vector_dims)
            cut = v.shape[1] - n_vec + 2
            t.zero_()
            t[:, :cut] = v[:, :cut]
            t[:, cut + extra :] = v[:, cut:]
            widened.append(name)
    return widened
