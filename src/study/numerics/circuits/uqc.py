"""The UQC families (docs/study.md#s1): single-qubit, full and partial encoding.

Each layer on each qubit q: RZ(2 (w_lq . s + b_lq)) then RY(2 phi_lq); a CZ ring between layers (not
after the last) when entanglement is on. Full encoding: every qubit sees all of s; partial: qubit q
sees chunk q of n equal chunks.
"""
from __future__ import annotations

import math
from typing import Any

import torch

from ...base.config import require
from .. import simulator as sim
from ..simulator import CZRing, Layer, Rotation
from .base import CircuitFamily, Params
from .registry import register


class _UQC(CircuitFamily):
    """Full-encoding UQC; the single-qubit and partial families specialise it."""

    groups = {"variational": ("phi",), "input_scaling": ("w", "b")}
    switches = ("entanglement",)

    def width(self) -> int:
        """How many features each qubit sees."""
        return self.d

    @classmethod
    def agent_switches(cls, config: Any) -> tuple[str, ...]:
        """Up to DENSE_MAX qubits the CZ ring is one diagonal per layer, so it can be ones for some agents."""
        return ("entanglement",) if config.n_qubits <= sim.DENSE_MAX else ()

    def encodings(self, w: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """w_lq . s_q for inputs x (A, B, d): (A, B, L, n)."""
        return torch.einsum("alqj,abj->ablq", w, x)

    def encodings_samples_last(self, w: torch.Tensor, xt: torch.Tensor) -> torch.Tensor:
        """The same for inputs xt (A, d, B): (A, L, n, B)."""
        return torch.einsum("alqj,ajb->alqb", w, xt)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        n, L = self.n, self.L
        return {"phi": (L, n), "w": (L, n, self.width()), "b": (L, n)}

    def init(self, g: torch.Generator) -> dict[str, torch.Tensor]:
        """Paper: phi ~ U[0, pi], w ~ N(0, 0.01) (std), b = 0; uniform_2pi: all ~ U[0, 2 pi] (docs/study.md#s6)."""
        shapes, dt = self.shapes(), self.dtype
        uniform = lambda name, hi: torch.rand(shapes[name], generator=g, dtype=dt) * hi  # noqa: E731
        if self.config.init == "uniform_2pi":
            return {"phi": uniform("phi", 2 * math.pi), "w": uniform("w", 2 * math.pi), "b": uniform("b", 2 * math.pi)}
        phi = uniform("phi", math.pi)
        w = torch.randn(shapes["w"], generator=g, dtype=dt) * 0.01
        return {"phi": phi, "w": w, "b": torch.zeros(shapes["b"], dtype=dt)}

    def gates(self, params: Params, x: torch.Tensor) -> list[Layer]:
        z = self.encodings(params["w"], x) + params["b"][:, None]
        phi = params["phi"][:, None]  # (A, 1, L, n)
        layers: list[Layer] = []
        for i in range(self.L):
            layers.append(Rotation("z", 2 * z[:, :, i]))
            layers.append(Rotation("y", 2 * phi[:, :, i]))
            if self.config.entanglement and i < self.L - 1:
                layers.append(CZRing())
        return layers

    def layers(self, params: Params) -> dict[str, torch.Tensor]:
        """The RY layers, real: layer 0 on |0...0> (A, 2^n) and the later ones per qubit (A, L-1, n, 2, 2)."""
        phi = params["phi"]
        cp, sp = torch.cos(phi), torch.sin(phi)
        R = torch.stack([cp, -sp, sp, cp], -1).reshape(*phi.shape, 2, 2)  # RY(2 phi), real: (A, L, n, 2, 2)
        R0, Rr = R.split([1, self.L - 1], dim=1)
        return {"col": sim.kron_columns(R0[:, 0]), "R": Rr}

    def state(self, params: Params, x: torch.Tensor, layers: dict[str, torch.Tensor] | None = None,
              real_grads: bool = False) -> torch.Tensor:
        """Fast path, samples last: the first-layer RZs on |0...0> are a global phase per sample; later RZs
        (with the diagonal CZ ring) are one elementwise phase, each RY layer one shared real product.
        ``real_grads``: the fast arithmetic's backward of the phase chain (study.numerics.simulator.phase_chain)."""
        L, cd = self.L, self.cdtype
        xt, cz = self.samples_last(x)
        z = self.encodings_samples_last(params["w"], xt) + params["b"][..., None]  # (A, L, n, B)
        layers = self.layers(params) if layers is None else layers
        Rr = layers["R"]
        g = -z[:, 0].sum(1)  # exp(-i sum_q z_q) per sample (A, B)
        if L > 1 and self.n > max(sim.DENSE_MAX, 2):  # larger circuits: one hand-differentiated chain
            col = layers["col"][..., None]  # RY layer 0 on |0...0>, shared: (A, 2^n, 1)
            psi = sim.phase_chain(col, 2 * z[:, 1:], g, Rr, self.config.entanglement, real_grads)
            return psi.transpose(-1, -2)
        phase = torch.complex(torch.cos(g), torch.sin(g)).to(cd)[:, None, :]
        psi = layers["col"].to(cd)[..., None] * phase
        if L > 1:
            D = sim.rz_phases(2 * z[:, 1:], cd)  # (A, L-1, 2^n, B)
            if cz is not None:
                D = D * cz[..., None, :, None]  # CZ ring before layers 1..L-1 (diagonal: commutes with the RZs)
            for d, r in zip(D.unbind(1), Rr.unbind(1), strict=True):
                psi = sim.apply_shared(psi * d, r)
        return psi.transpose(-1, -2)


@register
class UQCSingle(_UQC):
    """One qubit: w (L, 1, d)."""

    name = "uqc_single"
    label = "UQC, one qubit"

    @classmethod
    def check(cls, config: Any) -> None:
        require(config.n_qubits == 1, "model.n_qubits", config.n_qubits, "uqc_single has exactly one qubit")


@register
class UQCFull(_UQC):
    """Every qubit sees the whole observation: w (L, n, d)."""

    name = "uqc_full"
    label = "UQC, full encoding"


@register
class UQCPartial(_UQC):
    """Qubit q sees chunk q of n equal chunks of the observation: w (L, n, d/n)."""

    name = "uqc_partial"
    label = "UQC, partial encoding"

    @classmethod
    def check(cls, config: Any) -> None:
        n = config.n_qubits
        require(config.input_dim % n == 0, "model.input_dim", config.input_dim,
                f"partial encoding splits the input into n_qubits={n} equal chunks: d must be divisible by n")

    def width(self) -> int:
        return self.d // self.n

    def encodings(self, w: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        xs = x.reshape(*x.shape[:-1], self.n, -1)  # qubit q sees chunk q
        return torch.einsum("alqj,abqj->ablq", w, xs)

    def encodings_samples_last(self, w: torch.Tensor, xt: torch.Tensor) -> torch.Tensor:
        xs = xt.reshape(xt.shape[0], self.n, -1, xt.shape[-1])
        return torch.einsum("alqj,aqjb->alqb", w, xs)
