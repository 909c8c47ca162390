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
import math
import re
import struct
import zlib
from pathlib import Path

import numpy as np

from ._arrays import integer, real_array

HEADS = ("tanh_gaussian", "deterministic")
CHECKSUM_KEY = "gcrl.crc32"


def _is_count(v):
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


DTYPES = {"F32": ("<f4", b"\0"), "U64": ("<u8", b"\0u64")}


def _content_checksum(tensors, metadata):
    """The content checksum nets' `Tensors::content_checksum` writes: CRC-32 over each
    float32 tensor's name, a 0 byte, its shape (u64 each) and data, then the same for each
    uint64 tensor with the tag b"\\0u64" for the 0 byte, then each metadata entry but the
    checksum, each in name order."""
    crc = 0
    for dtype, tag in DTYPES.values():
        for name in sorted(n for n, t in tensors.items() if t.dtype == np.dtype(dtype)):
            t = tensors[name]
            crc = zlib.crc32(name.encode() + tag, crc)
            crc = zlib.crc32(b"".join(struct.pack("<Q", d) for d in t.shape), crc)
            crc = zlib.crc32(t.astype(dtype).tobytes(), crc)
    for key in sorted(k for k in metadata if k != CHECKSUM_KEY):
        crc = zlib.crc32(key.encode() + b"\0" + metadata[key].encode() + b"\0", crc)
    return crc


def read_safetensors(path):
    """The tensors (NumPy arrays: float32, or uint64 for ids and lengths, as in the replay
    server's checkpoint) and the metadata of a safetensors file. A file
    that breaks the format (a header that is not a JSON object of tensors, offsets outside
    the data, overlapping or gapped tensors, bytes left over) or fails the content
    checksum the learner writes (`gcrl.crc32`) raises ValueError naming the file."""
    p = Path(path)
    if p.exists() and not p.is_file() and not p.is_dir():  # a FIFO would block, a device never end
        raise ValueError(f"{path}: not a regular file")
    raw = p.read_bytes()

    def bad(message):
        return ValueError(f"{path}: {message}")

    if len(raw) < 8:
        raise bad("too short for a safetensors file")
    (n,) = struct.unpack("<Q", raw[:8])
    if 8 + n > len(raw):
        raise bad(f"header of {n} bytes runs past the end of the file")
    try:
        header = json.loads(raw[8 : 8 + n].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise bad(f"its header is not JSON ({e})") from None
    if not isinstance(header, dict):
        raise bad("its header is not a JSON object")
    metadata = header.pop("__metadata__", None)
    metadata = {} if metadata is None else metadata
    if not isinstance(metadata, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in metadata.items()
    ):
        raise bad("its __metadata__ is not a map of strings to strings")
    data = raw[8 + n :]
    tensors, spans = {}, []
    for name, info in header.items():
        if not isinstance(info, dict):
            raise bad(f"tensor {name}: its entry is not a JSON object")
        dtype, shape, offsets = info.get("dtype"), info.get("shape"), info.get("data_offsets")
        if dtype not in DTYPES:
            raise bad(f"tensor {name} is {dtype}, expected F32 or U64")
        if not (isinstance(shape, list) and all(_is_count(d) for d in shape)):
            raise bad(f"tensor {name}: shape {shape!r} is not a list of sizes")
        if not (
            isinstance(offsets, list)
            and len(offsets) == 2
            and all(_is_count(o) for o in offsets)
            and offsets[0] <= offsets[1] <= len(data)
        ):
            raise bad(
                f"tensor {name}: data_offsets {offsets!r} do not lie in the {len(data)} data bytes"
            )
        start, end = offsets
        element = np.dtype(DTYPES[dtype][0])
        if end - start != element.itemsize * math.prod(shape):
            raise bad(
                f"tensor {name}: shape {shape} needs {element.itemsize * math.prod(shape)} bytes, its offsets span {end - start}"
            )
        spans.append((start, end, name))
        tensors[name] = np.frombuffer(data[start:end], dtype=element).reshape(shape)
    at = 0
    for start, end, name in sorted(spans):
        if start != at:
            raise bad(
                f"tensor {name} starts at data byte {start}, expected {at} (tensors overlap or leave a gap)"
            )
        at = end
    if at != len(data):
        raise bad(f"{len(data) - at} bytes follow the last tensor")
    if CHECKSUM_KEY in metadata:
        stored = metadata[CHECKSUM_KEY]
        if not (stored.isascii() and stored.isdigit()) or int(stored) != _content_checksum(
            tensors, metadata
        ):
            raise bad("the content checksum does not match: the file is corrupt (or was edited)")
    return tensors, metadata


def _real_batch(what, value):
    """`value` as a 2-D float32 array of finite real numbers (a vector is a batch of one)."""
    arr = real_array(what, value)
    if arr.ndim not in (1, 2):
        raise ValueError(f"{what} must be a vector or a batch of vectors, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} holds a non-finite value")
    return np.atleast_2d(arr)


class Policy:
    """pi(s, g[, tau]) -> the deterministic action, on one input or a batch (leading axis).
    Only TDM's policy reads tau; the others ignore it, so one call serves every method."""

    def __init__(self, layers, head, obs_dim, goal_dim, act_dim, max_horizon=0):
        if head not in HEADS:
            raise ValueError(f"unknown policy head {head!r}, expected one of {HEADS}")
        if isinstance(layers, (str, bytes)) or not hasattr(layers, "__iter__"):
            raise TypeError(f"layers must be a list of (weight, bias) pairs, got {layers!r}")
        self.layers = []
        for i, layer in enumerate(layers):
            if not (isinstance(layer, (tuple, list)) and len(layer) == 2):
                raise TypeError(f"layer {i} must be a (weight, bias) pair, got {layer!r}")
            w, b = layer
            self.layers.append(
                (real_array(f"layer {i}'s weight", w), real_array(f"layer {i}'s bias", b))
            )
        if not self.layers:
            raise ValueError("a policy needs at least one layer")
        self.head = head
        self.max_horizon = integer("max_horizon", max_horizon)
        self.obs_dim, self.goal_dim, self.act_dim = (
            integer(what, v, 1)
            for what, v in (("obs_dim", obs_dim), ("goal_dim", goal_dim), ("act_dim", act_dim))
        )
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(
                    f"layer {i}: weight {w.shape} and bias {b.shape} are not [out, in] and [out]"
                )
            if i > 0 and w.shape[1] != self.layers[i - 1][0].shape[0]:
                raise ValueError(
                    f"layer {i} takes {w.shape[1]} inputs, layer {i - 1} gives "
                    f"{self.layers[i - 1][0].shape[0]}"
                )
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"layer {i} holds a non-finite parameter")
        inputs = self.obs_dim + self.goal_dim + (1 if self.max_horizon > 0 else 0)
        outputs = 2 * self.act_dim if head == "tanh_gaussian" else self.act_dim
        if self.layers[0][0].shape[1] != inputs or self.layers[-1][0].shape[0] != outputs:
            raise ValueError(
                f"the network maps {self.layers[0][0].shape[1]} inputs to "
                f"{self.layers[-1][0].shape[0]} outputs; the metadata says {inputs} -> {outputs}"
            )

    def __call__(self, obs, goal, tau=None):
        single = np.ndim(obs) == 1
        obs, goal = _real_batch("the observation", obs), _real_batch("the goal", goal)
        if obs.shape[1] != self.obs_dim or goal.shape[1] != self.goal_dim:
            raise ValueError(
                f"expected observations of {self.obs_dim} and goals of {self.goal_dim} values, "
                f"got {obs.shape[1]} and {goal.shape[1]}"
            )
        if len(obs) != len(goal):
            raise ValueError(f"{len(obs)} observations but {len(goal)} goals")
        parts = [obs, goal]
        if self.max_horizon > 0:
            if tau is None:
                raise ValueError("this policy (TDM) also takes the horizon tau")
            tau = _real_batch("tau", real_array("tau", tau).reshape(-1)).reshape(-1, 1)
            if len(tau) != len(obs) or not ((tau >= 0) & (tau <= self.max_horizon)).all():
                raise ValueError(
                    f"tau must be one horizon per input, each in [0, {self.max_horizon}]"
                )
            parts.append(tau)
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
    numbers = {}
    for key in ("policy.obs_dim", "policy.goal_dim", "policy.act_dim", "policy.max_horizon"):
        value = meta.get(key, "0")
        if not (value.isascii() and value.isdigit()):
            raise ValueError(f"{path}: metadata {key} = {value!r} is not a whole number")
        numbers[key] = int(value)
    found = {int(m[1]) for k in tensors if (m := re.fullmatch(r"policy\.(\d+)\.(weight|bias)", k))}
    layers = []
    for k in range(len(found)):
        names = (f"policy.{k}.weight", f"policy.{k}.bias")
        missing = [n for n in names if n not in tensors]
        if missing:
            raise ValueError(f"{path}: no {', '.join(missing)}, but layers up to {max(found)}")
        layers.append(tuple(tensors[n] for n in names))
    if not layers:
        raise ValueError(f"{path}: no policy network (policy.0.weight)")
    try:
        return Policy(
            layers,
            meta["policy.head"],
            numbers["policy.obs_dim"],
            numbers["policy.goal_dim"],
            numbers["policy.act_dim"],
            numbers["policy.max_horizon"],
        )
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
