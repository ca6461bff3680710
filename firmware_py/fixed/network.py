"""The FWNN (eq 9) and its Gaussian twin in Q-format, with the gradient adaptation and projection.

Same mathematics as firmware_py.control.fwnn.WaveletNetwork (read its docstring), in integers:

* inputs x_i, centres c_ji, dilations ω_ji, z_ji = ω_ji·(x_i − c_ji), q = z², memberships μ,
  μ', products φ_j and the derivatives ∂φ_j/∂c_ji, ∂φ_j/∂ω_ji: Q8.24;
* weights W_j, the output f̂ and its bound: Q16.16.

The product over the other inputs Π_{k≠i} μ_k is built from prefix and suffix products (2n
multiplies instead of n²; no division, so it stays exact when some μ_k = 0). The initial
parameters are the float network's, converted once, so both backends start identically.

Real-time safe: preallocated lists of ints, no allocation of ours per call.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.control.fwnn import WaveletNetwork
from firmware_py.fixed.qmath import (
    FRAC16,
    FRAC24,
    ONE24,
    Q_MAX,
    Q_MIN,
    check_fits,
    exp_neg,
    to_q,
)

_H24 = 1 << (FRAC24 - 1)
_H16 = 1 << (FRAC16 - 1)
_TWO24 = 2 * ONE24


class FixedWaveletNetwork:
    """Q-format twin of WaveletNetwork (same constructor arguments, same initial state)."""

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
        self._init = WaveletNetwork(
            n_inputs, n_nodes, input_range, basis=basis, seed=seed, center_spread=center_spread,
            center_bound=center_bound, dilation_min=dilation_min, dilation_max=dilation_max,
            weight_bound=weight_bound,
        )
        ref = self._init
        self.n_inputs = n_inputs
        self.n_nodes = n_nodes
        self.mexican = ref.mexican
        self.c_min = [check_fits("center_bound", v, FRAC24) for v in ref.c_min]
        self.c_max = [check_fits("center_bound", v, FRAC24) for v in ref.c_max]
        self.w_min = [check_fits("dilation_min", v, FRAC24) for v in ref.w_min]
        self.w_max = [check_fits("dilation_max", v, FRAC24) for v in ref.w_max]
        self.weight_bound = check_fits("weight_bound_nm", ref.weight_bound, FRAC16)
        rows = range(n_nodes)
        self.weights = [0] * n_nodes
        self.centers = [[0] * n_inputs for _ in rows]
        self.dilations = [[0] * n_inputs for _ in rows]
        self.phi = [0] * n_nodes
        self.dphi_dc = [[0] * n_inputs for _ in rows]
        self.dphi_dw = [[0] * n_inputs for _ in rows]
        self.output = 0
        self._mu = [0] * n_inputs
        self._dmu = [0] * n_inputs
        self._dx = [0] * n_inputs
        self._pre = [0] * (n_inputs + 1)
        self._suf = [0] * (n_inputs + 1)
        self._x = [0] * n_inputs
        self.reset()

    def reset(self) -> None:
        """The float network's initial parameters, converted to Q."""
        ref = self._init
        ref.reset()
        for j in range(self.n_nodes):
            self.weights[j] = to_q(ref.weights[j], FRAC16)
            for i in range(self.n_inputs):
                self.centers[j][i] = to_q(ref.centers[j][i], FRAC24)
                self.dilations[j][i] = to_q(ref.dilations[j][i], FRAC24)
        self.output = 0

    def evaluate(self, x: Sequence[int]) -> int:
        """f̂(x) in Q16.16 for inputs in Q8.24; fills φ, ∂φ/∂c, ∂φ/∂ω."""
        n_in = self.n_inputs
        mu = self._mu
        dmu = self._dmu
        dx = self._dx
        pre = self._pre
        suf = self._suf
        xs = self._x
        for i in range(n_in):
            xs[i] = x[i]
        mexican = self.mexican
        total = 0  # int64 accumulator, Q16.16 × Q8.24 products summed before one rounding
        for j in range(self.n_nodes):
            cj = self.centers[j]
            wj = self.dilations[j]
            for i in range(n_in):
                d = xs[i] - cj[i]
                d = Q_MAX if d > Q_MAX else (Q_MIN if d < Q_MIN else d)
                dx[i] = d
                z = (wj[i] * d + _H24) >> FRAC24
                z = Q_MAX if z > Q_MAX else (Q_MIN if z < Q_MIN else z)
                q = (z * z + _H24) >> FRAC24
                q = Q_MAX if q > Q_MAX else q
                e = exp_neg(q)
                if mexican:
                    m = ((ONE24 - q) * e + _H24) >> FRAC24  # (1 − q)·e, |.| ≤ 1
                    t = (z * e + _H24) >> FRAC24  # z·e, |.| ≤ 0.43
                    g = (t * (_TWO24 - q) + _H24) >> FRAC24  # z·e·(2 − q), |.| ≤ 1.2
                    dm = -2 * g
                else:
                    m = e
                    dm = -2 * ((z * e + _H24) >> FRAC24)
                mu[i] = Q_MIN if m < Q_MIN else m
                dmu[i] = dm
            pre[0] = ONE24
            for i in range(n_in):
                pre[i + 1] = (pre[i] * mu[i] + _H24) >> FRAC24
            suf[n_in] = ONE24
            for i in range(n_in - 1, -1, -1):
                suf[i] = (suf[i + 1] * mu[i] + _H24) >> FRAC24
            prod = pre[n_in]
            self.phi[j] = prod
            dc = self.dphi_dc[j]
            dw = self.dphi_dw[j]
            for i in range(n_in):
                others = (pre[i] * suf[i + 1] + _H24) >> FRAC24
                g = (dmu[i] * others + _H24) >> FRAC24
                v = -((wj[i] * g + _H24) >> FRAC24)
                dc[i] = Q_MAX if v > Q_MAX else (Q_MIN if v < Q_MIN else v)
                v = (dx[i] * g + _H24) >> FRAC24
                dw[i] = Q_MAX if v > Q_MAX else (Q_MIN if v < Q_MIN else v)
            total += self.weights[j] * prod
        out = (total + _H24) >> FRAC24
        out = Q_MAX if out > Q_MAX else (Q_MIN if out < Q_MIN else out)
        self.output = out
        return out

    def adapt(self, error: int, dt: int, rate_w: int, rate_c: int, rate_w_dil: int) -> None:
        """One Euler step of the gradient laws (error, dt in Q8.24; rates in Q16.16), then
        projection onto the parameter box."""
        n_in = self.n_inputs
        wb = self.weight_bound
        e_dt = (error * dt + _H24) >> FRAC24  # Q8.24
        # Per-law rates times e·dt, Q8.24 (each product saturated like the MCU would).
        kc = (e_dt * rate_c + _H16) >> FRAC16
        kc = Q_MAX if kc > Q_MAX else (Q_MIN if kc < Q_MIN else kc)
        kd = (e_dt * rate_w_dil + _H16) >> FRAC16
        kd = Q_MAX if kd > Q_MAX else (Q_MIN if kd < Q_MIN else kd)
        kw = (e_dt * rate_w + _H16) >> FRAC16
        kw = Q_MAX if kw > Q_MAX else (Q_MIN if kw < Q_MIN else kw)
        for j in range(self.n_nodes):
            wj_old = self.weights[j]
            cj = self.centers[j]
            dj = self.dilations[j]
            dc = self.dphi_dc[j]
            dw = self.dphi_dw[j]
            gc = (kc * wj_old + _H16) >> FRAC16  # r_c·e·dt·W_j, Q8.24
            gc = Q_MAX if gc > Q_MAX else (Q_MIN if gc < Q_MIN else gc)
            gd = (kd * wj_old + _H16) >> FRAC16
            gd = Q_MAX if gd > Q_MAX else (Q_MIN if gd < Q_MIN else gd)
            for i in range(n_in):
                c_new = cj[i] + ((gc * dc[i] + _H24) >> FRAC24)
                lo = self.c_min[i]
                hi = self.c_max[i]
                cj[i] = lo if c_new < lo else (hi if c_new > hi else c_new)
                d_new = dj[i] + ((gd * dw[i] + _H24) >> FRAC24)
                lo = self.w_min[i]
                hi = self.w_max[i]
                dj[i] = lo if d_new < lo else (hi if d_new > hi else d_new)
            # ΔW = r_W·e·dt·φ_j: Q8.24 × Q8.24 → Q16.16 in one rounding (shift 32).
            w_new = wj_old + ((kw * self.phi[j] + (1 << 31)) >> 32)
            self.weights[j] = -wb if w_new < -wb else (wb if w_new > wb else w_new)

    def within_bounds(self) -> bool:
        """True when every parameter lies in its box."""
        for j in range(self.n_nodes):
            if not -self.weight_bound <= self.weights[j] <= self.weight_bound:
                return False
            for i in range(self.n_inputs):
                if not self.c_min[i] <= self.centers[j][i] <= self.c_max[i]:
                    return False
                if not self.w_min[i] <= self.dilations[j][i] <= self.w_max[i]:
                    return False
        return True
