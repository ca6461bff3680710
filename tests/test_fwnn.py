"""FWNN/FBFN kernel: output, analytic derivatives vs finite differences, Lyapunov decrease."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from firmware_py.control.fwnn import WaveletNetwork


def _net(basis: str, seed: int = 3) -> WaveletNetwork:
    net = WaveletNetwork(4, 5, (0.2, 1.0, 1.5, 1.5), basis=basis, seed=seed, center_spread=0.5)
    rng = random.Random(seed)
    for j in range(5):
        net.weights[j] = rng.uniform(-2.0, 2.0)
    return net


def _reference(net: WaveletNetwork, x: list[float]) -> float:
    total = 0.0
    for j in range(net.n_nodes):
        prod = 1.0
        for i in range(net.n_inputs):
            z = net.dilations[j][i] * (x[i] - net.centers[j][i])
            mu = math.exp(-z * z)
            prod *= (1.0 - z * z) * mu if net.mexican else mu
        total += net.weights[j] * prod
    return total


@pytest.mark.parametrize("basis", ["mexican_hat", "gaussian"])
def test_output_matches_eq9(basis: str) -> None:
    net = _net(basis)
    rng = random.Random(1)
    for _ in range(20):
        x = [rng.uniform(-0.3, 0.3), rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 1)]
        assert net.evaluate(x) == pytest.approx(_reference(net, x), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("basis", ["mexican_hat", "gaussian"])
def test_derivatives_match_finite_differences(basis: str) -> None:
    net = _net(basis)
    x = [0.05, -0.3, 0.4, 0.8]
    net.evaluate(x)
    phi0 = list(net.phi)
    dc = [row[:] for row in net.dphi_dc]
    dw = [row[:] for row in net.dphi_dw]
    h = 1e-6
    for j in range(net.n_nodes):
        for i in range(net.n_inputs):
            for table, analytic in ((net.centers, dc), (net.dilations, dw)):
                keep = table[j][i]
                table[j][i] = keep + h
                net.evaluate(x)
                up = net.phi[j]
                table[j][i] = keep - h
                net.evaluate(x)
                down = net.phi[j]
                table[j][i] = keep
                numeric = (up - down) / (2 * h)
                assert analytic[j][i] == pytest.approx(numeric, rel=1e-5, abs=1e-8)
    net.evaluate(x)
    assert net.phi == pytest.approx(phi0)


@pytest.mark.parametrize("basis", ["mexican_hat", "gaussian"])
def test_adaptation_decreases_lyapunov_on_frozen_plant(basis: str) -> None:
    """Frozen plant ṡ = b·(C + f*(x)), C = −f̂(x) − k·s at a fixed x; f* is a network with
    different output weights (the part that enters linearly, where eq 24 is exact; centres and
    dilations adapt too and enter through the first-order Taylor term of eq 19).
    V = s²/2 + Σ|p* − p̂|²/(2 r) must not increase."""
    x = [0.05, -0.2, 0.3, 0.5]
    ideal = _net(basis, seed=4)
    est = _net(basis, seed=4)
    rng = random.Random(9)
    for j in range(5):
        est.weights[j] += rng.uniform(-0.5, 0.5)
    f_star = ideal.evaluate(x)
    b, k, dt = 2.0, 5.0, 1e-4
    r_w, r_c, r_o = 20.0, 0.05, 0.05
    s = 0.5

    def lyapunov() -> float:
        v = 0.5 * s * s
        for j in range(5):
            v += (ideal.weights[j] - est.weights[j]) ** 2 / (2 * r_w)
            for i in range(4):
                v += (ideal.centers[j][i] - est.centers[j][i]) ** 2 / (2 * r_c)
                v += (ideal.dilations[j][i] - est.dilations[j][i]) ** 2 / (2 * r_o)
        return v

    values = [lyapunov()]
    for step in range(20000):
        f_hat = est.evaluate(x)
        s += dt * b * (-f_hat - k * s + f_star)
        est.adapt(b * s, dt, r_w, r_c, r_o)  # error signal B·s (the yaw law's form)
        if step % 500 == 499:
            values.append(lyapunov())
    assert all(later <= earlier * (1 + 1e-6) for earlier, later in itertools.pairwise(values))
    assert values[-1] < 0.5 * values[0]


def test_projection_keeps_parameters_in_their_box() -> None:
    net = _net("mexican_hat")
    for _ in range(2000):
        net.evaluate([0.1, 0.5, -0.5, 1.0])
        net.adapt(1e3, 0.01, 1e3, 1e3, 1e3)
        assert net.within_bounds()
    assert max(abs(w) for w in net.weights) == pytest.approx(net.weight_bound)


def test_rejects_bad_basis_and_ranges() -> None:
    with pytest.raises(ValueError, match="basis"):
        WaveletNetwork(2, 5, (1.0, 1.0), basis="sinc")
    with pytest.raises(ValueError, match="input_range"):
        WaveletNetwork(2, 5, (1.0, 0.0))
