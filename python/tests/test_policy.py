"""gcrl.load_policy against the Rust forward pass: the fixtures (written by
`cargo run --release -p learner --example policy_fixture`, checked against the Rust code by
learner/tests/policy_fixture.rs) hold checkpoints and the actions the actors' policy takes at
stored inputs."""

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
