"""The bare reference loops of benchmarks/throughput.py compute the SARSA step they claim to."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("throughput_benchmark", REPO / "benchmarks" / "throughput.py")
throughput = importlib.util.module_from_spec(_spec)
sys.modules["throughput_benchmark"] = throughput
_spec.loader.exec_module(throughput)


def reference(kind: str, net: str):
    args = ([-1.0, -2.0], [1.0, 2.0], 6, 40, 4, net, 3, 0.01, np.random.default_rng(0))
    return (throughput.BareNumpy if kind == "numpy" else throughput.BareTorch)(*args)


@pytest.mark.parametrize("net", ["linear", "regular", "kwta"])
def test_bare_numpy_and_bare_torch_take_the_same_sarsa_steps(net):
    numpy_ref, torch_ref = reference("numpy", net), reference("torch", net)
    states = np.random.default_rng(1).uniform([-1, -2], [1, 2], (30, 2)).astype(np.float32)
    a = 0
    for t in range(0, 28):
        s2 = states[t : t + 2]
        (x, h, q), (x_t, h_t, q_t) = numpy_ref.forward(s2), torch_ref.forward(s2)
        np.testing.assert_allclose(q, q_t, rtol=1e-5, atol=1e-6)
        a_next = int(q[1].argmax())
        step = 0.01 * (-1.0 + 0.99 * q[1, a_next] - q[0, a])
        numpy_ref.update(x, h, a, step)
        torch_ref.update(x_t, h_t, a, step)
        a = a_next
    np.testing.assert_allclose(numpy_ref.W2, torch_ref.W2.numpy(), rtol=1e-5, atol=1e-6)
    if net != "linear":
        np.testing.assert_allclose(numpy_ref.W1, torch_ref.W1.numpy(), rtol=1e-5, atol=1e-6)


def test_the_numpy_rank_one_update_changes_w1_in_place_by_the_outer_product():
    ref = reference("numpy", "regular")
    x, h, _ = ref.forward(np.array([[0.1, 0.2], [0.3, -0.4]], dtype=np.float32))
    before, w2 = ref.W1.copy(), ref.W2[1].copy()
    ref.update(x, h, 1, 0.5)
    expected = before + np.outer(0.5 * w2 * h[0] * (1 - h[0]), x[0])
    np.testing.assert_allclose(ref.W1, expected, rtol=1e-6, atol=1e-9)
    assert not np.array_equal(ref.W1, before)


@pytest.mark.parametrize("net", ["linear", "kwta"])
def test_the_bare_compiled_loop_drives_the_engines_kernel(net):
    """The bare loop calls run_steps with its own settings: they must stay the engine's."""
    speed, steps_per_episode = throughput.bare_compiled_loop("sb3_kwta/PuddleWorld-v0", net, 400, 100)
    assert speed > 0 and 1 <= steps_per_episode <= 400


def test_the_classic_control_benchmarks_bare_loop_drives_the_engines_kernel():
    """benchmarks/classic_control.py's bare loop calls run_steps with the engine's own arguments."""
    spec = importlib.util.spec_from_file_location(
        "classic_control_benchmark", REPO / "benchmarks" / "classic_control.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["classic_control_benchmark"] = module
    spec.loader.exec_module(module)
    assert module.bare_rate("CartPole-v1", "linear", 2000, 0) > 0
