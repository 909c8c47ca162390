"""A learner checkpoint's policy as a NumPy callable or a `torch.nn.Module`.

The checkpoint (`runs/<run>/learner.safetensors`) holds the policy MLP as `policy.{l}.weight`
(`[out, in]`, PyTorch's layout) and `policy.{l}.bias`, and metadata saying how to run it:
`policy.head` (`tanh_gaussian`: 2 A outputs, mean then log-std, the action tanh(mean);
`deterministic`: A outputs u, the action tanh(u)), `policy.obs_dim`, `policy.goal_dim`,
`policy.act_dim` and `policy.max_horizon` (TDM: the input also holds the horizon tau). The
input is [s; g] (or [s; g; tau]), hidden layers use ReLU. The action returned is the
deterministic one, as the evaluation actor takes it.
"""

import json
import struct
from pathlib import Path

import numpy as np

HEADS = ("tanh_gaussian", "deterministic")


def read_safetensors(path):
    """The tensors (float32 NumPy arrays) and the metadata of a safetensors file."""
    raw = Path(path).read_bytes()
    if len(raw) < 8:
        raise ValueError(f"{path}: too short for a safetensors file")
    (n,) = struct.unpack("<Q", raw[:8])
    if 8 + n > len(raw):
        raise ValueError(f"{path}: header of {n} bytes runs past the end of the file")
    header = json.loads(raw[8 : 8 + n])
    metadata = header.pop("__metadata__", {}) or {}
    data = raw[8 + n :]
    tensors = {}
    for name, info in header.items():
        if info["dtype"] != "F32":
            raise ValueError(f"{path}: tensor {name} is {info['dtype']}, expected F32")
        start, end = info["data_offsets"]
        tensors[name] = np.frombuffer(data[start:end], dtype="<f4").reshape(info["shape"])
    return tensors, metadata


class Policy:
    """pi(s, g[, tau]) -> the deterministic action, on one input or a batch (leading axis)."""

    def __init__(self, layers, head, obs_dim, goal_dim, act_dim, max_horizon=0):
        if head not in HEADS:
            raise ValueError(f"unknown policy head {head!r}, expected one of {HEADS}")
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in layers]
        self.head, self.max_horizon = head, int(max_horizon)
        self.obs_dim, self.goal_dim, self.act_dim = int(obs_dim), int(goal_dim), int(act_dim)
        inputs = self.obs_dim + self.goal_dim + (1 if self.max_horizon > 0 else 0)
        outputs = 2 * self.act_dim if head == "tanh_gaussian" else self.act_dim
        if self.layers[0][0].shape[1] != inputs or self.layers[-1][0].shape[0] != outputs:
            raise ValueError(
                f"the network maps {self.layers[0][0].shape[1]} inputs to "
                f"{self.layers[-1][0].shape[0]} outputs; the metadata says {inputs} -> {outputs}"
            )

    def __call__(self, obs, goal, tau=None):
        obs, goal = np.asarray(obs, np.float32), np.asarray(goal, np.float32)
        single = obs.ndim == 1
        obs, goal = np.atleast_2d(obs), np.atleast_2d(goal)
        if obs.shape[1] != self.obs_dim or goal.shape[1] != self.goal_dim:
            raise ValueError(
                f"expected observations of {self.obs_dim} and goals of {self.goal_dim} values, "
                f"got {obs.shape[1]} and {goal.shape[1]}"
            )
        parts = [obs, goal]
        if self.max_horizon > 0:
            if tau is None:
                raise ValueError("this policy (TDM) also takes the horizon tau")
            parts.append(np.asarray(tau, np.float32).reshape(-1, 1))
        x = np.concatenate(parts, axis=1)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i + 1 < len(self.layers):
                x = np.maximum(x, 0.0)
        action = np.tanh(x[:, : self.act_dim])
        return action[0] if single else action

    def to_torch(self):
        """The same network as a `torch.nn.Module` (needs torch): forward(obs, goal[, tau])."""
        import torch

        policy = self

        class TorchPolicy(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.net = torch.nn.ModuleList()
                for w, b in policy.layers:
                    linear = torch.nn.Linear(w.shape[1], w.shape[0])
                    with torch.no_grad():
                        linear.weight.copy_(torch.from_numpy(w.copy()))
                        linear.bias.copy_(torch.from_numpy(b.copy()))
                    self.net.append(linear)

            def forward(self, obs, goal, tau=None):
                parts = [obs, goal]
                if policy.max_horizon > 0:
                    parts.append(tau.reshape(-1, 1))
                x = torch.cat(parts, dim=-1)
                for i, layer in enumerate(self.net):
                    x = layer(x)
                    if i + 1 < len(self.net):
                        x = torch.relu(x)
                return torch.tanh(x[..., : policy.act_dim])

        return TorchPolicy()


def load_policy(path):
    """The policy of a learner checkpoint (`learner.safetensors`), as a `Policy`."""
    tensors, meta = read_safetensors(path)
    missing = [
        k
        for k in ("policy.head", "policy.obs_dim", "policy.goal_dim", "policy.act_dim")
        if k not in meta
    ]
    if missing:
        raise ValueError(
            f"{path}: no {', '.join(missing)} in its metadata (written by an older learner?)"
        )
    layers, k = [], 0
    while f"policy.{k}.weight" in tensors:
        layers.append((tensors[f"policy.{k}.weight"], tensors[f"policy.{k}.bias"]))
        k += 1
    if not layers:
        raise ValueError(f"{path}: no policy network (policy.0.weight)")
    return Policy(
        layers,
        meta["policy.head"],
        meta["policy.obs_dim"],
        meta["policy.goal_dim"],
        meta["policy.act_dim"],
        meta.get("policy.max_horizon", 0),
    )
