"""The Skolik families (docs/study.md#s1): baseline (one encoding) and data re-uploading.

Parameters: theta (variational, RY then RZ angles per qubit) and lam (input scaling); the encoding
angle of feature s_q is atan(lam_q s_q) or, with ``model.encoding: linear``, lam_q s_q (docs/study.md#s1-2).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from ...base.config import require
from .. import simulator as sim
from ..simulator import CZRing, Layer, Rotation
from .base import CircuitFamily, Params
from .registry import register


class _Skolik(CircuitFamily):
    """What both Skolik families share: groups, checks, preprocessing and the variational layer."""

    groups = {"variational": ("theta",), "input_scaling": ("lam",)}
    switches = ("input_scaling", "output_scaling")

    angle_forms = ("atan", "linear")

    @classmethod
    def check(cls, config: Any) -> None:
        require(config.input_dim == config.n_qubits, "model.n_qubits", config.n_qubits,
                f"Skolik models encode one feature per qubit: n_qubits must equal the input size d={config.input_dim}")

    def angle(self, scaled: torch.Tensor) -> torch.Tensor:
        """The encoding angle of lam * s: atan of it, or itself under ``linear`` (docs/study.md#s1-2)."""
        return scaled if self.config.encoding == "linear" else torch.atan(scaled)

    @classmethod
    def observe(cls, features: np.ndarray, env: Any) -> np.ndarray:
        """Raw, unbounded observations are squashed by arctan before the encoding angle (docs/study.md#s3)."""
        return np.arctan(features) if env.unbounded else features

    def init(self, g: torch.Generator) -> dict[str, torch.Tensor]:
        shapes, dt = self.shapes(), self.dtype
        return {
            "theta": torch.rand(shapes["theta"], generator=g, dtype=dt) * math.pi,  # theta ~ U[0, pi]
            "lam": torch.ones(shapes["lam"], dtype=dt),
        }

    @staticmethod
    def variational(theta_l: torch.Tensor) -> list[Layer]:
        """RY(theta[..., 0]) then RZ(theta[..., 1]) on every qubit."""
        return [Rotation("y", theta_l[..., 0]), Rotation("z", theta_l[..., 1])]


@register
class SkolikBaseline(_Skolik):
    """Encoding RX(angle(lam s)) once, then L x (RY, RZ, CZ ring) (docs/study.md#s1)."""

    name = "skolik_baseline"
    label = "Skolik baseline"

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {"theta": (self.L, self.n, 2), "lam": (self.n,)}

    def gates(self, params: Params, x: torch.Tensor) -> list[Layer]:
        layers: list[Layer] = [Rotation("x", self.angle(params["lam"][:, None, :] * x))]
        for i in range(self.L):
            layers += self.variational(params["theta"][:, None, i])
            if self.config.entanglement:
                layers.append(CZRing())
        return layers

    def layers(self, params: Params) -> dict[str, torch.Tensor]:
        """RZ RY per qubit and layer (A, L, n, 2, 2); up to DENSE_MAX qubits their dense products with the CZ ring."""
        a, b = params["theta"].unbind(-1)
        V = _rz_ry(b, a, self.cdtype)  # (A, L, n, 2, 2)
        if self.n > sim.DENSE_MAX:
            return {"V": V}
        U = sim.kron_matrices(V)
        cz = sim.constant("cz", self.n, self.dtype, V.device) if self.config.entanglement else None
        return {"U": U if cz is None else cz[:, None] * U}  # CZ ring after the layer: diag(cz) U

    def state(self, params: Params, x: torch.Tensor, layers: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        """Fast path: RX(x) on |0...0> (the only per-sample gates), then the shared layers as dense or blocked
        products (see the samples-last section of study.numerics.simulator)."""
        xt, cz = self.samples_last(x)
        half = self.angle(params["lam"][:, :, None] * xt) / 2  # (A, n, B)
        zero = torch.zeros_like(half)
        col = torch.complex(torch.stack([torch.cos(half), zero], -2), torch.stack([zero, -torch.sin(half)], -2))
        psi = sim.kron_vectors(col.to(self.cdtype).movedim(-1, 1)).transpose(-1, -2)  # RX|0> = (cos, -i sin)
        layers = self.layers(params) if layers is None else layers
        if self.n <= sim.DENSE_MAX:
            for u in layers["U"].unbind(1):
                psi = sim.apply_dense(psi, u)
            return psi.transpose(-1, -2)
        for v in layers["V"].unbind(1):
            psi = sim.apply_shared(psi, v)
            psi = psi if cz is None else psi * cz[:, None]
        return psi.transpose(-1, -2)


@register
class SkolikReuploading(_Skolik):
    """L x (RY, RZ, CZ ring, RX(angle(lam_l s))), then a final RY, RZ layer (docs/study.md#s1, authors' order)."""

    name = "skolik_reuploading"
    label = "Skolik re-uploading"

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {"theta": (self.L + 1, self.n, 2), "lam": (self.L, self.n)}

    def gates(self, params: Params, x: torch.Tensor) -> list[Layer]:
        enc = self.angle(params["lam"][:, None, :, :] * x[:, :, None, :])  # (A, B, L, n)
        layers: list[Layer] = []
        for i in range(self.L):
            layers += self.variational(params["theta"][:, None, i])
            if self.config.entanglement:
                layers.append(CZRing())
            layers.append(Rotation("x", enc[:, :, i]))
        return layers + self.variational(params["theta"][:, None, self.L])

    def layers(self, params: Params) -> dict[str, torch.Tensor]:
        """V_0|0> as a state and the V_l H per qubit (above DENSE_MAX qubits), or up to DENSE_MAX qubits the state
        H^n CZ V_0|0> (A, 2^n, 1) and the dense products H^n CZ (V_l H) (A, L-1, 2^n, 2^n) and V_L H (A, 1, ...)."""
        n, L, cd = self.n, self.L, self.cdtype
        col0, VH = _skolik_reupload_mats(params["theta"], cd)  # (A, n, 2) and (A, L, n, 2, 2)
        psi = sim.kron_vectors(col0)  # (A, 2^n): V_0 |0>
        if n > sim.DENSE_MAX:
            return {"psi": psi, "VH": VH}
        HC = sim.constant("hcz" if self.config.entanglement else "hd", n, cd, psi.device)  # H^n diag(cz)
        mid, last = sim.kron_matrices(VH).split([L - 1, 1], dim=1)  # (V_l H) on every qubit
        return {"psi": torch.matmul(psi, HC.T)[..., None], "mid": torch.matmul(HC, mid), "last": last}

    def state(self, params: Params, x: torch.Tensor, layers: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        """Fast path with RX(e) = H RZ(e) H: between two encodings the shared part is H CZ V_l H."""
        n, L, cd = self.n, self.L, self.cdtype
        xt, cz = self.samples_last(x)
        layers = self.layers(params) if layers is None else layers
        D = sim.rz_phases(self.angle(params["lam"][:, :, :, None] * xt[:, None]), cd).unbind(1)  # L x (A, 2^n, B)
        psi = layers["psi"]
        if n <= sim.DENSE_MAX:
            U = list(layers["mid"].unbind(1)) + [layers["last"][:, 0]]
            for i in range(L):
                psi = sim.apply_dense(psi * D[i], U[i])
            return psi.transpose(-1, -2)
        H = sim.constant("h", n, self.dtype, xt.device)
        psi = psi if cz is None else psi * cz
        psi = sim.apply_shared(psi[..., None], H)
        VH = layers["VH"].unbind(1)
        for i in range(L):
            psi = sim.apply_shared(psi * D[i], VH[i])
            if i < L - 1:
                psi = psi if cz is None else psi * cz[:, None]
                psi = sim.apply_shared(psi, H)
        return psi.transpose(-1, -2)


def _rz_ry(b: torch.Tensor, a: torch.Tensor, cdtype: torch.dtype) -> torch.Tensor:
    """RZ(b) RY(a) per element: [[e^-ib/2 c, -e^-ib/2 s], [e^ib/2 s, e^ib/2 c]], c, s of a/2."""
    ca, sa = torch.cos(a / 2), torch.sin(a / 2)
    cb, sb = torch.cos(b / 2), torch.sin(b / 2)
    re = torch.stack([ca, -sa, sa, ca], -1) * cb[..., None]
    im = torch.stack([-ca, sa, sa, ca], -1) * sb[..., None]
    return torch.complex(re, im).to(cdtype).reshape(*re.shape[:-1], 2, 2)


def _skolik_reupload_mats(theta: torch.Tensor, cdtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """From theta (A, L+1, n, 2): V_0|0> per qubit (A, n, 2) and V_l H per qubit for l >= 1 (A, L, n, 2, 2).

    V = RZ(b) RY(a). V_0|0> = (e^{-ib/2} c, e^{ib/2} s); V H = cos(b/2) M - i sin(b/2) Z M with
    M = RY(a) H = [[p, q], [q, -p]], p = (c - s)/sqrt2, q = (c + s)/sqrt2 (c, s of a/2).
    """
    half = theta / 2
    (ca, cb), (sa, sb) = torch.cos(half).unbind(-1), torch.sin(half).unbind(-1)
    col = torch.complex(torch.stack([ca, sa], -1) * cb[..., None], torch.stack([-ca, sa], -1) * sb[..., None])
    p, q = (ca - sa) * math.sqrt(0.5), (ca + sa) * math.sqrt(0.5)
    re = torch.stack([p, q, q, -p], -1) * cb[..., None]
    im = torch.stack([-p, -q, q, -p], -1) * sb[..., None]
    vh = torch.complex(re, im).reshape(*re.shape[:-1], 2, 2)
    return col[:, 0].to(cdtype), vh[:, 1:].to(cdtype)
