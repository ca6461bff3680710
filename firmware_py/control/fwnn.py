"""Fuzzy wavelet neural network kernel (the paper's eq 9) and its Gaussian (FBFN) twin.

f̂(x) = Σ_j W_j·φ_j(x),  φ_j(x) = Π_i μ(z_ji),  z_ji = ω_ji·(x_i − c_ji)

with the Mexican-hat membership μ(z) = (1 − z²)·exp(−z²) (FWNN) or the Gaussian
μ(z) = exp(−z²) (FBFN, the paper's ref [12]). ``evaluate`` also fills the analytic derivatives
the adaptation laws need (eq 19): ∂φ_j/∂c_ji = −ω_ji·μ'(z_ji)·Π_{k≠i} μ(z_jk) and
∂φ_j/∂ω_ji = (x_i − c_ji)·μ'(z_ji)·Π_{k≠i} μ(z_jk), with μ'(z) = −2z·exp(−z²)·(2 − z²)
(Mexican hat) or −2z·exp(−z²) (Gaussian).

``adapt(e, dt)`` is the gradient law common to eqs 25 and 44: Ẇ = r_W·φ·e,
ċ = r_c·(∂φ/∂c)ᵀ·W·e, ω̇ = r_ω·(∂φ/∂ω)ᵀ·W·e, where e is the law's error signal (B6·s_y for the
yaw law, −Δ·S for the posture law; the positive factors are folded into the rates). After each
step every parameter is projected onto its box (the bounds of Assumption 1 taken per element:
|W_j| ≤ W_max, c_ji ∈ [c_min_i, c_max_i], ω_ji ∈ [ω_min_i, ω_max_i]); projection onto a convex
set that contains the ideal parameters never increases the Lyapunov function.

Real-time safe: all storage is preallocated lists of floats; no allocation per call; plain
scalar arithmetic (ports to Q-format: the only transcendental is exp of a non-positive number).
Written so that mypyc (tools/build-native) turns it into direct C: the input is copied into a
list first, loops are ``for i in range(n)`` and ``math.exp`` is called by name (a local alias
or a stored range object would be a generic Python call or iteration in compiled code).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

BASES = ("mexican_hat", "gaussian")


class WaveletNetwork:
    """A single-output network of n_nodes product nodes over n_inputs inputs."""

    def __init__(
        self,
        n_inputs: int,
        n_nodes: int,
        input_range: Sequence[float],
        basis: str = "mexican_hat",
        seed: int = 0,
        center_spread: float = 0.1,
        center_bound: float = 1.5,
        dilation_min: float = 0.2,
        dilation_max: float = 5.0,
        weight_bound: float = 100.0,
    ) -> None:
        if basis not in BASES:
            raise ValueError(f"basis must be one of {BASES}, got {basis!r}")
        if len(input_range) != n_inputs or any(r <= 0.0 for r in input_range):
            raise ValueError("input_range needs one positive range per input")
        self.n_inputs = n_inputs
        self.n_nodes = n_nodes
        self.mexican = basis == "mexican_hat"
        self.basis = basis
        self._range = [float(r) for r in input_range]
        self.c_min = [-center_bound * r for r in self._range]
        self.c_max = [center_bound * r for r in self._range]
        self.w_min = [dilation_min / r for r in self._range]
        self.w_max = [dilation_max / r for r in self._range]
        self.weight_bound = float(weight_bound)
        self._seed = seed
        self._spread = center_spread
        rows = range(n_nodes)
        self.weights = [0.0] * n_nodes
        self.centers = [[0.0] * n_inputs for _ in rows]
        self.dilations = [[0.0] * n_inputs for _ in rows]
        self.phi = [0.0] * n_nodes
        self.dphi_dc = [[0.0] * n_inputs for _ in rows]
        self.dphi_dw = [[0.0] * n_inputs for _ in rows]
        self.output = 0.0
        self._mu = [0.0] * n_inputs
        self._dmu = [0.0] * n_inputs
        self._dx = [0.0] * n_inputs
        self._x_last = [0.0] * n_inputs
        self._pre = [0.0] * n_inputs
        self.reset()

    def reset(self) -> None:
        """Back to the initial parameters: small random centres and weights, unit dilations."""
        rng = random.Random(self._seed)
        for j in range(self.n_nodes):
            self.weights[j] = rng.uniform(-0.01, 0.01)
            for i in range(self.n_inputs):
                r = self._range[i]
                self.centers[j][i] = rng.uniform(-self._spread, self._spread) * r
                self.dilations[j][i] = (1.0 + rng.uniform(-0.1, 0.1)) / r
        self.output = 0.0

    def evaluate(self, x: Sequence[float]) -> float:
        """Compute f̂(x), φ and the derivatives ∂φ/∂c, ∂φ/∂ω (stored on the object)."""
        return self.evaluate_adapt(x, 0.0, 0.0, 0.0, 0.0, 0.0)

    def adapt(self, error: float, dt_s: float, rate_w: float, rate_c: float, rate_w_dil: float
              ) -> None:
        """One Euler step of the gradient laws at the point of the last evaluate(), then
        projection onto the parameter box (evaluate_adapt at that point: the same numbers)."""
        self.evaluate_adapt(self._x_last, error, dt_s, rate_w, rate_c, rate_w_dil)

    def evaluate_adapt(self, x: Sequence[float], error: float, dt_s: float, rate_w: float,
                       rate_c: float, rate_w_dil: float) -> float:
        """f̂(x) at the current parameters (with φ, ∂φ/∂c, ∂φ/∂ω stored), then, unless error is
        0 (the dead zone), one Euler step of the gradient laws and the projection.

        Node by node: node j's step needs only its own φ_j, derivatives and W_j, so updating it
        right after it is evaluated gives the same numbers as evaluating every node first. The
        product over k ≠ i of μ_k is the product before i times the product after i (a forward
        and a backward pass, 3·n multiplications per node instead of n², and no division, so a
        membership at its zero is no special case)."""
        n_in = self.n_inputs
        mu = self._mu
        dmu = self._dmu
        dx = self._dx
        pre = self._pre
        x_last = self._x_last
        for i in range(n_in):
            x_last[i] = x[i]
        mexican = self.mexican
        weights = self.weights
        phi = self.phi
        adapting = error != 0.0
        base = dt_s * error
        step_w = base * rate_w
        wb = self.weight_bound
        c_min = self.c_min
        c_max = self.c_max
        w_min = self.w_min
        w_max = self.w_max
        total = 0.0
        for j in range(self.n_nodes):
            cj = self.centers[j]
            wj = self.dilations[j]
            prod = 1.0
            for i in range(n_in):
                d = x_last[i] - cj[i]
                dx[i] = d
                z = wj[i] * d
                q = z * z
                e = math.exp(-q)
                if mexican:
                    m = (1.0 - q) * e
                    dmu[i] = -2.0 * z * e * (2.0 - q)
                else:
                    m = e
                    dmu[i] = -2.0 * z * e
                mu[i] = m
                pre[i] = prod
                prod *= m
            phi[j] = prod
            w_old = weights[j]
            total += w_old * prod
            dc = self.dphi_dc[j]
            dw = self.dphi_dw[j]
            post = 1.0
            if not adapting:
                for i in range(n_in - 1, -1, -1):
                    g = dmu[i] * pre[i] * post
                    post *= mu[i]
                    dc[i] = -wj[i] * g
                    dw[i] = dx[i] * g
                continue
            gain = base * w_old
            gain_c = rate_c * gain
            gain_d = rate_w_dil * gain
            for i in range(n_in - 1, -1, -1):
                g = dmu[i] * pre[i] * post
                post *= mu[i]
                g_c = -wj[i] * g
                g_w = dx[i] * g
                dc[i] = g_c
                dw[i] = g_w
                v = cj[i] + gain_c * g_c
                lo = c_min[i]
                hi = c_max[i]
                cj[i] = lo if v < lo else (hi if v > hi else v)
                v = wj[i] + gain_d * g_w
                lo = w_min[i]
                hi = w_max[i]
                wj[i] = lo if v < lo else (hi if v > hi else v)
            v = w_old + step_w * prod
            weights[j] = -wb if v < -wb else (wb if v > wb else v)
        self.output = total
        return total

    def within_bounds(self) -> bool:
        """True when every parameter lies in its box (used by tests and health checks)."""
        for j in range(self.n_nodes):
            if not -self.weight_bound <= self.weights[j] <= self.weight_bound:
                return False
            for i in range(self.n_inputs):
                if not self.c_min[i] <= self.centers[j][i] <= self.c_max[i]:
                    return False
                if not self.w_min[i] <= self.dilations[j][i] <= self.w_max[i]:
                    return False
        return True
