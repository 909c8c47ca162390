"""gcrl.load_policy against the Rust forward pass: the fixtures (written by
`cargo run --release -p learner --example policy_fixture`, checked against the Rust code by
learner/tests/policy_fixture.rs) hold checkpoints and the actions the actors' policy takes at
stored inputs."""

import json
import os
import struct
from pathlib import Path

import gcrl
import numpy as np
import pytest

FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.mark.parametrize("name", ["sac", "tdm"])
def test_numpy_policy_takes_the_rust_actions(name):
    policy = gcrl.load_policy(FIXTURES / f"{name}.safetensors")
    io, _ = gcrl.read_safetensors(FIXTURES / f"{name}.io.safetensors")
    got = policy(io["obs"], io["goal"], io["tau"])
    np.testing.assert_allclose(got, io["action"], rtol=0, atol=2e-6)
    # One input at a time gives the same.
    np.testing.assert_allclose(
        policy(io["obs"][3], io["goal"][3], io["tau"][3]), io["action"][3], rtol=0, atol=2e-6
    )
    assert (name == "tdm") == (policy.max_horizon > 0)
    # A uint64 tensor (written by nets' Tensors, its checksum verified on reading), exact.
    assert io["row"].dtype == np.uint64 and io["row"].shape == (16, 1)
    assert io["row"][:, 0].tolist() == [2**64 - 1 - i for i in range(16)]


@pytest.mark.parametrize("name", ["sac", "tdm"])
def test_torch_module_takes_the_rust_actions(name):
    torch = pytest.importorskip("torch")
    module = gcrl.load_policy(FIXTURES / f"{name}.safetensors").to_torch()
    io, _ = gcrl.read_safetensors(FIXTURES / f"{name}.io.safetensors")
    with torch.no_grad():
        got = module(*(torch.from_numpy(io[k].copy()) for k in ("obs", "goal", "tau")))
    np.testing.assert_allclose(got.numpy(), io["action"], rtol=0, atol=2e-6)


def test_bad_inputs_and_files_are_refused_with_their_reason(tmp_path):
    policy = gcrl.load_policy(FIXTURES / "tdm.safetensors")
    with pytest.raises(ValueError, match="horizon"):
        policy(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="observations of 2"):
        policy(np.zeros(3), np.zeros(2), 1.0)
    short = tmp_path / "short.safetensors"
    short.write_bytes(b"abc")
    with pytest.raises(ValueError, match="too short"):
        gcrl.load_policy(short)
    io = FIXTURES / "sac.io.safetensors"  # tensors, but no policy metadata
    with pytest.raises(ValueError, match="metadata"):
        gcrl.load_policy(io)


def _rewrite(src, dst, edit_header=None, edit_data=None):
    """A copy of the safetensors file `src` at `dst`, its JSON header and data edited."""
    raw = src.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header, data = json.loads(raw[8 : 8 + n]), bytearray(raw[8 + n :])
    if edit_header:
        header = edit_header(header)
    if edit_data:
        edit_data(data)
    text = json.dumps(header).encode()
    dst.write_bytes(struct.pack("<Q", len(text)) + text + bytes(data))
    return dst


def test_damaged_or_malformed_checkpoints_are_refused_naming_the_file(tmp_path):
    src = FIXTURES / "sac.safetensors"
    path = tmp_path / "bad.safetensors"

    def flip(data):
        data[100] ^= 0x01  # one bit of a weight

    def without_bias(header):
        del header["policy.1.bias"]
        return header

    def past_the_end(header):
        header["policy.0.bias"]["data_offsets"][1] += 1 << 20
        return header

    def retyped(header, dtype):  # policy.0.bias holds 32 floats, 128 bytes
        header["policy.0.bias"]["dtype"] = dtype
        return header

    def checksum_dropped(header):
        del header["__metadata__"]["gcrl.crc32"]
        return header

    cases = [
        (dict(edit_data=flip), "checksum"),
        (dict(edit_header=lambda h: []), "not a JSON object"),
        (dict(edit_header=past_the_end), "data_offsets"),
        (dict(edit_header=lambda h: {**h, "policy.0.bias": "x"}), "policy.0.bias"),
        (dict(edit_header=lambda h: {**h, "__metadata__": []}), "__metadata__"),
        (dict(edit_header=lambda h: retyped(h, "I32")), "I32, expected F32 or U64"),
        (dict(edit_header=lambda h: retyped(h, "U64")), "needs 256 bytes"),
    ]
    for edits, reason in cases:
        _rewrite(src, path, **edits)
        with pytest.raises(ValueError, match=reason) as e:
            gcrl.load_policy(path)
        assert str(path) in str(e.value)
    # Without its checksum (a file from elsewhere), the structure is still checked.
    _rewrite(src, path, edit_header=lambda h: without_bias(checksum_dropped(h)))
    with pytest.raises(ValueError, match="follow the last tensor|gap|policy.1.bias"):
        gcrl.load_policy(path)
    fifo = tmp_path / "fifo.safetensors"
    os.mkfifo(fifo)  # reading it whole would block for ever
    with pytest.raises(ValueError, match="not a regular file"):
        gcrl.read_safetensors(fifo)
    raw = src.read_bytes()
    path.write_bytes(raw + b"\0\0\0\0")
    with pytest.raises(ValueError, match="follow the last tensor"):
        gcrl.read_safetensors(path)


def test_policy_inputs_are_checked():
    tdm = gcrl.load_policy(FIXTURES / "tdm.safetensors")
    obs, goal = np.zeros(tdm.obs_dim), np.zeros(tdm.goal_dim)
    tdm(obs, goal, 1.0)
    for tau in (-1.0, tdm.max_horizon + 1.0, np.nan):
        with pytest.raises(ValueError, match="tau"):
            tdm(obs, goal, tau)
    with pytest.raises(TypeError, match="real numbers"):
        tdm(["a", "b"], goal, 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        tdm(np.full(tdm.obs_dim, np.nan), goal, 1.0)
    with pytest.raises(ValueError, match="2 observations but 3 goals"):
        tdm(np.zeros((2, tdm.obs_dim)), np.zeros((3, tdm.goal_dim)), [1.0, 1.0])
    with pytest.raises(ValueError, match="tau must be a rectangular"):
        tdm(np.zeros((2, tdm.obs_dim)), np.zeros((2, tdm.goal_dim)), [[1.0], [1.0, 2.0]])
    w0, b0 = tdm.layers[0]
    with pytest.raises(ValueError, match="layer 1"):
        gcrl.Policy([(w0, b0), (w0, b0)], "deterministic", 2, 2, 2, 9)


@pytest.mark.parametrize(
    "change, error, reason",
    [
        ({"obs_dim": "2"}, TypeError, "obs_dim must be an integer"),
        ({"goal_dim": True}, TypeError, "goal_dim must be an integer"),
        ({"act_dim": 2.9}, TypeError, "act_dim must be an integer"),
        ({"act_dim": 0}, ValueError, "act_dim must be an integer at least 1"),
        ({"max_horizon": 0.5}, TypeError, "max_horizon must be an integer"),
        ({"max_horizon": -1}, ValueError, "max_horizon must be an integer at least 0"),
        ({"layers": None}, TypeError, "layers must be a list"),
        ({"layers": "w"}, TypeError, "layers must be a list"),
        ({"layers": [np.zeros((2, 2))]}, TypeError, "layer 0 must be a"),
        ({"layers": [(["a", "b"], [0.0])]}, TypeError, "layer 0's weight"),
        ({"layers": [(np.zeros((1, 2)), np.zeros(1, complex))]}, TypeError, "layer 0's bias"),
    ],
)
def test_policy_arguments_of_the_wrong_kind_are_refused_by_name(change, error, reason):
    tdm = gcrl.load_policy(FIXTURES / "tdm.safetensors")
    args = {
        "layers": tdm.layers,
        "head": tdm.head,
        "obs_dim": tdm.obs_dim,
        "goal_dim": tdm.goal_dim,
        "act_dim": tdm.act_dim,
        "max_horizon": tdm.max_horizon,
    }
    gcrl.Policy(**args)  # as loaded, it is accepted
    with pytest.raises(error, match=reason):
        gcrl.Policy(**{**args, **change})
