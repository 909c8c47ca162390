#!/usr/bin/env python3
"""One RIS learner iteration in PyTorch on the CPU: the side-by-side speed anchor that
bench/ris_vs_torch.sh (through bench/ris_vs_torch.py) times against the project's Rust update
(learner/src/algorithms/ris, `cargo bench -p learner --bench update`).

RIS: Chane-Sane, Schmid & Laptev, "Goal-Conditioned Reinforcement Learning with Imagined
Subgoals", ICML 2021 (section 3, appendix B, hyperparameters of appendix D). Written from the
paper and from the Rust implementation, doing the same work per iteration, in the same order:

1. critic (Eq. 1, no entropy term): a' ~ pi(.|s', g),
       y = r + gamma (1 - done) min_i Qtarg_i(s', a', g)                    [no_grad]
       L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2, one Adam step (lr 1e-3);
2. high-level policy pi_H(s_g | s, g) = Laplace(loc, scale) (Eq. 7, appendix B):
       V(x, y) = min_i Q_i(x, tanh(mean_pi(x, y)), y)                       [no_grad]
       C(s_g) = max(|clip(V(s, s_g), -100, 0)|, |clip(V(s_g, g), -100, 0)|)
       w = softmax_b((C(loc) - C(s_g)) / lambda),  lambda = 0.1,  s_g = stored states
       L_H = -mean_b(w_b log pi_H(s_g,b | s_b, g_b)), one Adam step (lr 1e-4);
3. actor (Eqs. 8-9, 18-19): u = mean + std * eps, a = tanh(u),
       s_g^i ~ pi_H(.|s, g), i = 1..10                                      [no_grad]
       log prior(u) = log((1/I) sum_i N(u; mean'(s, s_g^i), std'(s, s_g^i)) + 1e-16)
         with pi' the EMA policy (its parameters and the subgoals held fixed: [no_grad]),
         by log-sum-exp; the state part of the EMA policy's first layer is multiplied once
         per sample, not once per subgoal (as the Rust prior does)
       L_pi = mean_b(alpha (log N(u; mean, std) - log prior(u)) - min_i Q_i(s, a, g)),
         alpha = 0.1, one Adam step (lr 1e-3) of the policy only;
4. Polyak averaging (tau 0.005) of the target critics and of the EMA policy.

Networks: [256, 256] ReLU MLPs (policy 2S -> 2A, pi_H 2S -> 2S, twin critics 2S + A -> 1);
both heads clamp their log-std / log-scale to [-20, 2] (zero gradient outside, as
nets/src/gaussian.rs and nets/src/laplace.rs). Gradients are taken only for the network
being stepped (`backward(inputs=...)`). Differences in work that PyTorch's autograd
imposes: the actor's gradient of min_i Q_i flows back through both critics (zeros in the
columns where the other is smaller) and through the critics' whole first-layer input, where
the Rust update backpropagates each column through its smaller critic only, to the action
rows only.

The batch is synthetic (uniform in [-1, 1], reward -1, about 10% done, the same batch every
iteration, as the Rust benchmark); 3 warm-up iterations, then `iters` timed ones.

usage: python torch_ris_update.py [batch] [state_dim] [action_dim] [iters] [threads]
       (defaults 2048 31 8 30 2); prints one line ending in "(X ms/update)".
"""

import copy
import math
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

B = int(sys.argv[1]) if len(sys.argv) > 1 else 2048
S = int(sys.argv[2]) if len(sys.argv) > 2 else 31
A = int(sys.argv[3]) if len(sys.argv) > 3 else 8
N = int(sys.argv[4]) if len(sys.argv) > 4 else 30
T = int(sys.argv[5]) if len(sys.argv) > 5 else 2
torch.set_num_threads(T)
torch.manual_seed(0)

# RIS defaults (appendix D, the ant; config/src/algorithms/ris.rs RisConfig::default()).
HIDDEN = (256, 256)
GAMMA, TAU, ALPHA, LAMBDA, N_SUB, PRIOR_EPS = 0.99, 0.005, 0.1, 0.1, 10, 1e-16
CRITIC_LR, ACTOR_LR, HIGH_LR = 1e-3, 1e-3, 1e-4
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # both heads (Gaussian log-std, Laplace log-scale)
VALUE_CLIP = 100.0
HALF_LN_2PI = 0.5 * math.log(2.0 * math.pi)
LN_2 = math.log(2.0)


def mlp(n_in, n_out):
    layers, k = [], n_in
    for h in HIDDEN:
        layers += [nn.Linear(k, h), nn.ReLU()]
        k = h
    layers.append(nn.Linear(k, n_out))
    return nn.Sequential(*layers)


policy = mlp(2 * S, 2 * A)  # pi(a | s, g): mean rows, then raw log-std rows
high = mlp(2 * S, 2 * S)  # pi_H(s_g | s, g): location, then raw log-scale
critics = [mlp(2 * S + A, 1) for _ in range(2)]
targets = [copy.deepcopy(q) for q in critics]
ema = copy.deepcopy(policy)  # pi': the prior's actor, never stepped by an optimiser
for net in targets + [ema]:
    net.requires_grad_(False)

policy_params = list(policy.parameters())
high_params = list(high.parameters())
critic_params = [p for q in critics for p in q.parameters()]
target_params = [p for q in targets for p in q.parameters()]
ema_params = list(ema.parameters())
# Adam is elementwise: one optimiser over both critics is two independent Adams.
critic_opt = torch.optim.Adam(critic_params, lr=CRITIC_LR, foreach=True)
actor_opt = torch.optim.Adam(policy_params, lr=ACTOR_LR, foreach=True)
high_opt = torch.optim.Adam(high_params, lr=HIGH_LR, foreach=True)


def location_scale(out, d):
    """(location, clamped log-scale, scale) of a head's output (location columns first)."""
    log_scale = out[..., d:].clamp(LOG_STD_MIN, LOG_STD_MAX)
    return out[..., :d], log_scale, log_scale.exp()


def twin_min(nets, x, act, y):
    inp = torch.cat([x, act, y], -1)
    return torch.min(nets[0](inp), nets[1](inp)).squeeze(-1)


@torch.no_grad()
def values(x, y):
    """V(x, y) = min_i Q_i(x, tanh(mean_pi(x, y)), y) with the online policy and critics."""
    mean = policy(torch.cat([x, y], -1))[:, :A]
    return twin_min(critics, x, torch.tanh(mean), y)


def subgoal_cost(v1, v2):
    return torch.maximum(v1.clamp(-VALUE_CLIP, 0.0).abs(), v2.clamp(-VALUE_CLIP, 0.0).abs())


def standard_laplace(shape):
    """Standard Laplace draws by the inverse CDF of a uniform in (-1, 1)."""
    u = torch.rand(shape).clamp_(min=1e-7).mul_(2.0).sub_(1.0)
    return -torch.sign(u) * torch.log1p(-u.abs())


@torch.no_grad()
def ema_components(s, sg):
    """mean', log-std', std' of pi'(.|s_j, s_g^ij) for sg of shape (I, B, S); the state part
    of the first layer is computed once per sample and shared by its I subgoals."""
    first = ema[0]
    h = F.linear(s, first.weight[:, :S], first.bias)  # B x H
    h = h + (sg.reshape(-1, S) @ first.weight[:, S:].t()).view(N_SUB, B, -1)  # I x B x H
    out = ema[2:](torch.relu(h))
    return location_scale(out, A)


def polyak(dst, src):
    if hasattr(torch, "_foreach_lerp_"):
        torch._foreach_lerp_(dst, src, TAU)
    else:
        for t, p in zip(dst, src):
            t.lerp_(p, TAU)


def critic_step(s, a, r, s2, done, g):
    with torch.no_grad():
        mean, _, std = location_scale(policy(torch.cat([s2, g], 1)), A)
        a2 = torch.tanh(mean + std * torch.randn(B, A))
        y = r + GAMMA * (1.0 - done) * twin_min(targets, s2, a2, g)
    inp = torch.cat([s, a, g], 1)
    loss = 0.5 * sum(((q(inp).squeeze(1) - y) ** 2).mean() for q in critics)
    critic_opt.zero_grad(set_to_none=True)
    loss.backward(inputs=critic_params)
    critic_opt.step()


def high_level_step(s, g, sg):
    loc, log_scale, scale = location_scale(high(torch.cat([s, g], 1)), S)
    with torch.no_grad():
        p = loc.detach()
        # Pairs (s, s_g) | (s_g, g) | (s, loc) | (loc, g): the cost of the candidates and
        # the baseline, C at pi_H's location.
        v = values(torch.cat([s, sg, s, p]), torch.cat([sg, g, p, g]))
        cost = subgoal_cost(v[:B], v[B : 2 * B])
        baseline = subgoal_cost(v[2 * B : 3 * B], v[3 * B :])
        w = torch.softmax((baseline - cost) / LAMBDA, 0)
    log_p = (-LN_2 - log_scale - (sg - loc).abs() / scale).sum(1)
    loss = -(w * log_p).mean()
    high_opt.zero_grad(set_to_none=True)
    loss.backward(inputs=high_params)
    high_opt.step()


def actor_step(s, g):
    mean, log_std, std = location_scale(policy(torch.cat([s, g], 1)), A)
    u = mean + std * torch.randn(B, A)
    act = torch.tanh(u)
    log_pi = (-0.5 * ((u - mean) / std) ** 2 - log_std).sum(1) - A * HALF_LN_2PI
    # The prior: I subgoals from pi_H, the EMA policy's Gaussians at them (no gradient to
    # either); the gradient reaches u only.
    with torch.no_grad():
        loc, _, scale = location_scale(high(torch.cat([s, g], 1)), S)
        sg = loc + scale * standard_laplace((N_SUB, B, S))
        p_mean, p_log_std, p_std = ema_components(s, sg)
    z = (u - p_mean) / p_std  # I x B x A
    component = (-0.5 * z * z - p_log_std).sum(2) - A * HALF_LN_2PI  # I x B
    floor = torch.full((1, B), math.log(N_SUB * PRIOR_EPS))
    # log((1/I) sum_i exp(l_i) + eps) = logsumexp(l_1..l_I, log(I eps)) - log I
    log_prior = torch.logsumexp(torch.cat([component, floor], 0), 0) - math.log(N_SUB)
    q = twin_min(critics, s, act, g)
    loss = (ALPHA * (log_pi - log_prior) - q).mean()
    actor_opt.zero_grad(set_to_none=True)
    loss.backward(inputs=policy_params)
    actor_opt.step()


def step(s, a, r, s2, done, g, sg):
    critic_step(s, a, r, s2, done, g)
    high_level_step(s, g, sg)
    actor_step(s, g)
    with torch.no_grad():
        polyak(target_params, critic_params)
        polyak(ema_params, policy_params)


def uniform(*shape):
    return torch.rand(*shape) * 2.0 - 1.0


# Synthetic batch: states, next states, goals and subgoal candidates (stored states).
s, s2, g, sg = (uniform(B, S) for _ in range(4))
a = uniform(B, A)
r = torch.full((B,), -1.0)
done = (uniform(B) > 0.8).float()
batch = (s, a, r, s2, done, g, sg)

for _ in range(3):
    step(*batch)
t = time.perf_counter()
for _ in range(N):
    step(*batch)
dt = time.perf_counter() - t
print(
    f"torch {torch.__version__} threads={T} batch={B} state={S} action={A}: "
    f"{N / dt:.2f} RIS updates/s ({1000 * dt / N:.1f} ms/update)"
)
