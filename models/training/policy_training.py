"""PPO on a per-step reward in the position-control env of the cutting task (paper §IV-C, FACTS §1–2).

Env (batched, ``envs`` in parallel): an episode draws a training scene (its latent is the observation's
object part), starts at the fixed start s, and runs ``horizon`` (30) steps; the action is a raw 3-vector a_t,
the next tip position is ``eef_{t+1} = min + (max − min)·sigmoid(a_t)`` (absolute position control, the
executor tracks it), the step reward is r(latent, eef_{t+1}). Observation = [latent, eef] (the policy's
layout). The policy is :class:`models.networks.ActorCritic` (actor [256, 128, 64] SELU, learned
state-independent log-std, initial std 1), sampling std = exp(log_std) (the ``std`` convention).

PPO: GAE(γ, λ) advantages (normalised per batch), clipped surrogate, value MSE, optional entropy bonus,
gradient clipping, Adam (the log-std in its own group with ``log_std_lr``; both learning rates decay
linearly to ``lr_final_fraction`` of their start over the iterations). The policy may observe box-scaled
positions (``eef_norm``, :mod:`models.training.eef_norm`); the env and the reward work in metres. Step
rewards are standardised by the mean/std of the reward over uniform box positions of the training scenes
(measured once at the start).

Two rewards: :func:`learned_step_reward` (the T-REX net; the learned-reward policy) and
:func:`gt_step_reward` (ε/(‖eef − b‖² + ε) = the ground truth scaled to (0, 1]; the oracle policy).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F

from models.manifest import NoiseConvention
from models.networks import ActorCritic, RewardNet
from models.training.box_norm import BoxNorm
from models.training.checkpoint import load_checkpoint, save_checkpoint
from models.training.config import PolicyConfig
from models.training.progress import log, progress
from models.training.suboptimal_demos import GT_EPSILON

__all__ = ["StepReward", "learned_step_reward", "gt_step_reward", "PolicyResult", "train_policy", "squash"]

StepReward = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``reward(scene_index (E,), eef (E, 3) [m]) → (E,)``."""


def squash(raw: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """``lo + (hi − lo)·sigmoid(raw)``: raw actions (..., 3) → absolute positions (..., 3) [m]."""
    return lo + (hi - lo) * torch.sigmoid(raw)


def learned_step_reward(
    net: RewardNet, latents: npt.ArrayLike, eef_norm: BoxNorm | None = None
) -> StepReward:
    """The learned per-step reward of scenes with latents (S, latent); the object branch computed once.

    ``eef_norm``: the net was trained on scaled positions (:class:`BoxNorm`); the reward still takes metres.
    """
    net.eval()
    lat = torch.as_tensor(np.asarray(latents, np.float32))
    with torch.no_grad():
        obj_share = net.object_share(lat)  # (S, 128)

    def reward(idx: torch.Tensor, eef: torch.Tensor) -> torch.Tensor:
        e = eef if eef_norm is None else eef_norm.apply_torch(eef)
        with torch.no_grad():
            return net.reward_with_share(e, obj_share[idx])

    return reward


def gt_step_reward(attachments: npt.ArrayLike, eps: float = GT_EPSILON) -> StepReward:
    """Ground-truth reward ε/(‖eef − b‖² + ε) ∈ (0, 1] of scenes with attachments b (S, 3) [m]."""
    b = torch.as_tensor(np.asarray(attachments, np.float32))

    def reward(idx: torch.Tensor, eef: torch.Tensor) -> torch.Tensor:
        d2 = ((eef - b[idx]) ** 2).sum(-1)
        return eps / (d2 + eps)

    return reward


def _split_forward(
    seq: torch.nn.Sequential, policy: ActorCritic, lat_u: torch.Tensor, u_idx: torch.Tensor, eef: torch.Tensor
) -> torch.Tensor:
    """``seq([latent, eef])`` with the latent's share of the first layer computed once per episode.

    lat_u (U, latent) the episodes' latents, u_idx (n,) the episode of each sample, eef (n, 3) [m]. The
    latent columns of the first layer are applied to U rows instead of n = U·T (the dominant cost: 256 of
    the 259 inputs); autograd sums the gradient over an episode's samples through the index.
    """
    first = seq[0]
    assert isinstance(first, torch.nn.Linear)
    w = first.weight
    h = F.linear(lat_u, w[:, policy.latent_slice()], first.bias)[u_idx] + F.linear(
        eef, w[:, policy.eef_slice()]
    )
    for layer in list(seq)[1:]:
        h = layer(h)
    return h


@dataclass(frozen=True, eq=False)
class PolicyResult:
    """The trained policy and its training curve (mean final GT distance [m] when attachments were given)."""

    policy: ActorCritic
    history: list[dict[str, float]]


def train_policy(
    reward: StepReward,
    latents: npt.ArrayLike,
    box_min: npt.ArrayLike,
    box_max: npt.ArrayLike,
    start: npt.ArrayLike,
    horizon: int,
    cfg: PolicyConfig,
    seed: int,
    checkpoint: str | Path | None,
    label: str = "policy",
    attachments: npt.ArrayLike | None = None,
    show_progress: bool = True,
    eef_norm: BoxNorm | None = None,
) -> PolicyResult:
    """Train an :class:`ActorCritic` by PPO on ``reward`` over training scenes with latents (S, latent).

    ``attachments`` (S, 3) [m], optional, is only LOGGED (distance of the last step to b): never a reward.
    ``eef_norm``: the policy observes scaled positions (fold it in at export with
    :func:`~models.training.eef_norm.fold_policy_eef`); the reward always gets metres.
    """
    scale = (lambda x: x) if eef_norm is None else eef_norm.apply_torch
    lat = torch.as_tensor(np.asarray(latents, np.float32))
    n_scenes = lat.shape[0]
    lo = torch.as_tensor(np.asarray(box_min, np.float32))
    hi = torch.as_tensor(np.asarray(box_max, np.float32))
    s0 = torch.as_tensor(np.asarray(start, np.float32))
    att = None if attachments is None else torch.as_tensor(np.asarray(attachments, np.float32))
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed + 1)
    policy = ActorCritic(latent=lat.shape[1], initial_std=cfg.initial_std)
    nets = [p for n, p in policy.named_parameters() if n != "log_std"]
    opt = torch.optim.Adam(
        [{"params": nets, "lr": cfg.lr}, {"params": [policy.log_std], "lr": cfg.log_std_lr}], eps=1e-5
    )
    # reward standardisation from uniform box positions of the training scenes (fixed for the run)
    with torch.no_grad():
        k = min(20_000, 40 * n_scenes)
        idx = torch.randint(0, n_scenes, (k,), generator=gen)
        pos = lo + (hi - lo) * torch.rand(k, 3, generator=gen)
        r0 = reward(idx, pos)
        r_mean, r_std = float(r0.mean()), float(r0.std().clamp_min(1e-8))
    start_it, history = 0, []
    state = load_checkpoint(checkpoint) if checkpoint is not None else None
    if state is not None:
        policy.load_state_dict(state["policy"])
        opt.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
        start_it, history = int(state["iteration"]), list(state["history"])
        r_mean, r_std = float(state["r_mean"]), float(state["r_std"])
        log(f"{label}: resuming at iteration {start_it}/{cfg.iterations}")
    e, t_len = cfg.envs, horizon
    with progress(label, cfg.iterations - start_it, show_progress) as advance:
        for it in range(start_it, cfg.iterations):
            # linear learning-rate decay towards lr_final_fraction (a function of the iteration: resumable)
            frac = 1.0 - (1.0 - cfg.lr_final_fraction) * it / max(1, cfg.iterations - 1)
            for group, base in zip(opt.param_groups, (cfg.lr, cfg.log_std_lr), strict=True):
                group["lr"] = base * frac
            scene = torch.randint(0, n_scenes, (e,), generator=gen)
            lat_e = lat[scene]
            eef = torch.empty(t_len, e, 3)
            acts = torch.empty(t_len, e, 3)
            logp = torch.empty(t_len, e)
            vals = torch.empty(t_len, e)
            rews = torch.empty(t_len, e)
            p = s0.expand(e, 3)
            env = torch.arange(e)
            with torch.no_grad():
                std = policy.log_std.exp()
                for t in range(t_len):
                    ps = scale(p)
                    mean = _split_forward(policy.actor, policy, lat_e, env, ps)
                    a = mean + std * torch.randn(e, 3, generator=gen)
                    eef[t], acts[t] = ps, a
                    vals[t] = _split_forward(policy.critic, policy, lat_e, env, ps).squeeze(-1)
                    logp[t] = torch.distributions.Normal(mean, std).log_prob(a).sum(-1)  # type: ignore[no-untyped-call]
                    p = squash(a, lo, hi)
                    rews[t] = (reward(scene, p) - r_mean) / r_std
                adv = torch.zeros(t_len, e)
                last = torch.zeros(e)
                for t in reversed(range(t_len)):
                    nv = vals[t + 1] if t + 1 < t_len else torch.zeros(e)
                    delta = rews[t] + cfg.gamma * nv - vals[t]
                    last = delta + cfg.gamma * cfg.lam * last
                    adv[t] = last
                ret = adv + vals
            final_d = (
                float(((p - att[scene]) ** 2).sum(-1).sqrt().mean()) if att is not None else float("nan")
            )
            f_eef, f_act = eef.reshape(-1, 3), acts.reshape(-1, 3)
            f_logp, f_adv, f_ret = logp.reshape(-1), adv.reshape(-1), ret.reshape(-1)
            f_adv = (f_adv - f_adv.mean()) / (f_adv.std() + 1e-8)
            f_env = env.repeat(t_len)  # flat index t·E + env → env
            n = f_eef.shape[0]
            mb = n // cfg.minibatches
            for _ in range(cfg.epochs):
                perm = torch.randperm(n, generator=gen)
                for b in range(cfg.minibatches):
                    j = perm[b * mb : (b + 1) * mb]
                    mean = _split_forward(policy.actor, policy, lat_e, f_env[j], f_eef[j])
                    dist = torch.distributions.Normal(mean, policy.effective_std(NoiseConvention.STD))
                    new_logp = dist.log_prob(f_act[j]).sum(-1)  # type: ignore[no-untyped-call]
                    ratio = (new_logp - f_logp[j]).exp()
                    a_j = f_adv[j]
                    pg = -torch.min(ratio * a_j, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a_j).mean()
                    value = _split_forward(policy.critic, policy, lat_e, f_env[j], f_eef[j]).squeeze(-1)
                    v_loss = (value - f_ret[j]).pow(2).mean()
                    ent = dist.entropy().sum(-1).mean()  # type: ignore[no-untyped-call]
                    loss = pg + cfg.value_coef * v_loss - cfg.entropy_coef * ent
                    opt.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
                    opt.step()
            rec = {
                "iteration": float(it + 1),
                "mean_step_reward": float(rews.mean()),
                "final_gt_distance": final_d,
                "std_mean": float(policy.log_std.detach().exp().mean()),
            }
            history.append(rec)
            advance(1, r=rec["mean_step_reward"], d=final_d, std=rec["std_mean"])
            if (it + 1) % 25 == 0 or it + 1 == cfg.iterations:
                log(
                    f"{label} it {it + 1}/{cfg.iterations}: step reward {rec['mean_step_reward']:.3f} "
                    f"final distance to b {final_d * 1e3:.1f} mm, std {rec['std_mean']:.3g}"
                )
                if checkpoint is not None:
                    save_checkpoint(
                        checkpoint,
                        {
                            "policy": policy.state_dict(),
                            "optimizer": opt.state_dict(),
                            "generator": gen.get_state(),
                            "iteration": it + 1,
                            "history": history,
                            "r_mean": r_mean,
                            "r_std": r_std,
                        },
                    )
    policy.eval()
    return PolicyResult(policy, history)
