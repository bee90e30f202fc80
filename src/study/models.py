"""The paper's circuit models (SPEC S1), many agents stacked along a leading dimension.

A :class:`Model` is stateless: it holds the config and turns a parameter dict
(every tensor with a leading agent dimension A) and inputs (A, batch, d) into
Q-values (A, batch, actions). Keeping the parameters outside the model makes
target networks, masked optimiser steps and parameter-shift checks plain
tensor operations.

Parameter names and groups (S2's learning rates are per group):

====================  =============================  ===================
family                ``variational``                ``input_scaling``
====================  =============================  ===================
skolik_baseline       theta (A, L, n, 2)             lam (A, n)
skolik_reuploading    theta (A, L+1, n, 2)           lam (A, L, n)
uqc_single/full       phi (A, L, n)                  w (A, L, n, d), b (A, L, n)
uqc_partial           phi (A, L, n)                  w (A, L, n, d/n), b (A, L, n)
====================  =============================  ===================

and ``output_scaling``: w_out (A, actions) for every family.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

import torch

from .config import ConfigError, field, from_dict, require
from . import simulator as sim
from .simulator import CZRing, Layer, Observables, Rotation, parse_pauli

Family = Literal["skolik_baseline", "skolik_reuploading", "uqc_single", "uqc_full", "uqc_partial"]
FAMILIES: tuple[str, ...] = Family.__args__  # type: ignore[attr-defined]
GROUPS = ("variational", "input_scaling", "output_scaling")


@dataclass(frozen=True)
class ModelConfig:
    """One circuit model of SPEC S1; the same keys as the ``model:`` block of a params YAML."""

    family: Family = field("skolik_reuploading", "circuit family (SPEC S1.1-S1.3)")
    n_qubits: int = field(4, "number of qubits n (uqc_single requires 1)")
    n_layers: int = field(5, "number of layers L")
    input_dim: int = field(4, "size d of the (preprocessed) observation or feature vector")
    observables: tuple[str, ...] = field(("Z0Z1", "Z2Z3"), "one Pauli string per action/output, e.g. Z0Z1")
    entanglement: bool = field(True, "CZ ring between layers (SPEC S1); off gives product-state UQC")
    input_scaling: bool = field(True, "train the input scaling (Skolik lambda, UQC w and b)")
    output_scaling: bool = field(True, "train the output weights w_out (else fixed at 1)")
    rescaling: Literal["skolik", "expectation"] = field("skolik", "f(e) = (e+1)/2 (skolik) or e (SPEC S1.4)")
    init: Literal["paper", "uniform_2pi"] = field("paper", "paper: SPEC S1.5; uniform_2pi: phi, w, b ~ U[0, 2pi] (S6)")
    precision: Literal["complex64", "complex128"] = field("complex64", "state-vector precision")

    def __post_init__(self):
        require(self.family in FAMILIES, "model.family", self.family, f"must be one of {', '.join(FAMILIES)}")
        require(isinstance(self.n_qubits, int) and self.n_qubits >= 1, "model.n_qubits", self.n_qubits, "must be >= 1")
        require(isinstance(self.n_layers, int) and self.n_layers >= 1, "model.n_layers", self.n_layers, "must be >= 1")
        require(isinstance(self.input_dim, int) and self.input_dim >= 1, "model.input_dim", self.input_dim, "must be >= 1")
        require(self.rescaling in ("skolik", "expectation"), "model.rescaling", self.rescaling, "must be 'skolik' or 'expectation'")
        require(self.init in ("paper", "uniform_2pi"), "model.init", self.init, "must be 'paper' or 'uniform_2pi'")
        require(len(self.observables) >= 1, "model.observables", self.observables, "list at least one Pauli string")
        for obs in self.observables:
            try:
                parse_pauli(obs, self.n_qubits)
            except ValueError as e:
                raise ConfigError(f"model.observables={obs!r}: {e}") from None
        if self.family == "uqc_single":
            require(self.n_qubits == 1, "model.n_qubits", self.n_qubits, "uqc_single has exactly one qubit")
        if self.family == "uqc_partial":
            require(
                self.input_dim % self.n_qubits == 0,
                "model.input_dim",
                self.input_dim,
                f"partial encoding splits the input into n_qubits={self.n_qubits} equal chunks: d must be divisible by n",
            )
        if self.family.startswith("skolik"):
            require(
                self.input_dim == self.n_qubits,
                "model.input_dim",
                self.input_dim,
                f"Skolik models encode one feature per qubit: d must equal n_qubits={self.n_qubits}",
            )

    @property
    def n_actions(self) -> int:
        return len(self.observables)


class Model:
    """A stack of independent agents of one circuit model (SPEC S1)."""

    def __init__(self, config: ModelConfig):
        self.config = config
        self.n = config.n_qubits
        self.L = config.n_layers
        self.observables = Observables(config.observables, config.n_qubits)
        self.cdtype = getattr(torch, config.precision)
        self.dtype = torch.float32 if config.precision == "complex64" else torch.float64
        self.skolik = config.family.startswith("skolik")

    # ------------------------------------------------------------------ parameters

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-agent shape of every parameter tensor."""
        c, n, L = self.config, self.n, self.L
        if c.family == "skolik_baseline":
            shapes = {"theta": (L, n, 2), "lam": (n,)}
        elif c.family == "skolik_reuploading":
            shapes = {"theta": (L + 1, n, 2), "lam": (L, n)}
        else:
            dq = c.input_dim // n if c.family == "uqc_partial" else c.input_dim
            shapes = {"phi": (L, n), "w": (L, n, dq), "b": (L, n)}
        shapes["w_out"] = (c.n_actions,)
        return shapes

    def groups(self) -> dict[str, tuple[str, ...]]:
        """Parameter names of each optimiser group (SPEC S2)."""
        if self.skolik:
            return {"variational": ("theta",), "input_scaling": ("lam",), "output_scaling": ("w_out",)}
        return {"variational": ("phi",), "input_scaling": ("w", "b"), "output_scaling": ("w_out",)}

    def trainable_groups(self) -> tuple[str, ...]:
        """The groups an optimiser updates; the others stay at their initial values."""
        c = self.config
        flags = {"variational": True, "input_scaling": c.input_scaling, "output_scaling": c.output_scaling}
        return tuple(g for g in GROUPS if flags[g])

    def init_params(self, seeds: Sequence[int], device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        """Initial parameters of len(seeds) agents, agent k drawn from its own generator seeds[k]."""
        per_agent = [self._init_one(int(s)) for s in seeds]
        return {k: torch.stack([p[k] for p in per_agent]).to(device) for k in per_agent[0]}

    def _init_one(self, seed: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(seed)
        shapes, dt = self.shapes(), self.dtype
        uniform = lambda shape, hi: torch.rand(shape, generator=g, dtype=dt) * hi  # noqa: E731
        p: dict[str, torch.Tensor] = {}
        if self.skolik:
            p["theta"] = uniform(shapes["theta"], math.pi)  # S1.5: theta ~ U[0, pi]
            p["lam"] = torch.ones(shapes["lam"], dtype=dt)
        elif self.config.init == "uniform_2pi":  # S1.5 / S6: barren-plateau initialisation
            p["phi"] = uniform(shapes["phi"], 2 * math.pi)
            p["w"] = uniform(shapes["w"], 2 * math.pi)
            p["b"] = uniform(shapes["b"], 2 * math.pi)
        else:
            p["phi"] = uniform(shapes["phi"], math.pi)
            p["w"] = torch.randn(shapes["w"], generator=g, dtype=dt) * 0.01  # N(0, 0.01) as std
            p["b"] = torch.zeros(shapes["b"], dtype=dt)
        p["w_out"] = torch.ones(shapes["w_out"], dtype=dt)
        return p

    def check_params(self, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Validate an explicitly given parameter dict (names and (A, ...) shapes); returns it."""
        shapes = self.shapes()
        missing = set(shapes) - set(params)
        extra = set(params) - set(shapes)
        if missing or extra:
            raise ValueError(f"parameters: expected {sorted(shapes)}, missing {sorted(missing)}, unknown {sorted(extra)}")
        A = None
        for k, shape in shapes.items():
            t = params[k]
            if tuple(t.shape[1:]) != shape:
                raise ValueError(f"parameter {k}: per-agent shape must be {shape}, got {tuple(t.shape[1:])}")
            if A is not None and t.shape[0] != A:
                raise ValueError(f"parameter {k}: has {t.shape[0]} agents, others have {A}")
            A = t.shape[0]
        return params

    # ------------------------------------------------------------------ circuit

    def circuit(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> list[Layer]:
        """The gate layers for inputs x (A, B, d); per-agent angles broadcast as (A, 1, n)."""
        c, L = self.config, self.L
        if x.dim() != 3 or x.shape[-1] != c.input_dim:
            raise ValueError(f"inputs must have shape (agents, batch, {c.input_dim}), got {tuple(x.shape)}")
        x = x.to(self.dtype)
        layers: list[Layer] = []
        if c.family == "skolik_baseline":
            lam = params["lam"][:, None, :]
            layers.append(Rotation("x", torch.atan(lam * x)))  # S1.2: angle atan(lambda s)
            for l in range(L):
                layers += self._skolik_variational(params["theta"][:, None, l])
                if c.entanglement:
                    layers.append(CZRing())
        elif c.family == "skolik_reuploading":
            enc = torch.atan(params["lam"][:, None, :, :] * x[:, :, None, :])  # (A, B, L, n)
            for l in range(L):
                layers += self._skolik_variational(params["theta"][:, None, l])
                if c.entanglement:
                    layers.append(CZRing())
                layers.append(Rotation("x", enc[:, :, l]))
            layers += self._skolik_variational(params["theta"][:, None, L])
        else:
            w, b = params["w"], params["b"]
            if c.family == "uqc_partial":
                xs = x.reshape(*x.shape[:-1], self.n, -1)  # qubit q sees chunk q (S1.3)
                z = torch.einsum("alqj,abqj->ablq", w, xs)
            else:
                z = torch.einsum("alqj,abj->ablq", w, x)
            z = z + b[:, None]
            phi = params["phi"][:, None]  # (A, 1, L, n)
            for l in range(L):
                layers.append(Rotation("z", 2 * z[:, :, l]))
                layers.append(Rotation("y", 2 * phi[:, :, l]))
                if c.entanglement and l < L - 1:
                    layers.append(CZRing())
        return layers

    @staticmethod
    def _skolik_variational(theta_l: torch.Tensor) -> list[Layer]:
        return [Rotation("y", theta_l[..., 0]), Rotation("z", theta_l[..., 1])]

    def state(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Final states (A, B, 2^n) of :meth:`circuit`, computed in the samples-last form.

        Every non-diagonal gate of S1.1-S1.3 is shared by an agent's samples and every
        per-sample gate is an RZ (RX = H RZ H), so each layer is one matmul over all samples
        plus one elementwise phase (see the samples-last section of study.simulator).
        """
        c = self.config
        if x.dim() != 3 or x.shape[-1] != c.input_dim:
            raise ValueError(f"inputs must have shape (agents, batch, {c.input_dim}), got {tuple(x.shape)}")
        xt = x.to(self.dtype).transpose(-1, -2)  # (A, d, B): samples last
        cz = sim.constant("cz", self.n, self.dtype, x.device) if c.entanglement else None
        if c.family == "skolik_baseline":
            psi = self._state_skolik_baseline(params, xt, cz)
        elif c.family == "skolik_reuploading":
            psi = self._state_skolik_reuploading(params, xt, cz)
        else:
            psi = self._state_uqc(params, xt, cz)
        return psi.transpose(-1, -2)

    def _state_skolik_baseline(self, params, xt, cz) -> torch.Tensor:
        """S1.1: RX(x) on |0...0> (the only per-sample gates), then L x (RY, RZ, CZ ring)."""
        cd = self.cdtype
        half = torch.atan(params["lam"][:, :, None] * xt) / 2  # (A, n, B)
        zero = torch.zeros_like(half)
        col = torch.complex(torch.stack([torch.cos(half), zero], -2), torch.stack([zero, -torch.sin(half)], -2))
        psi = sim.kron_vectors(col.to(cd).movedim(-1, 1)).transpose(-1, -2)  # RX|0> = (cos, -i sin): (A, 2^n, B)
        a, b = params["theta"].unbind(-1)
        V = _rz_ry(b, a, cd)  # (A, L, n, 2, 2)
        if self.n <= sim.DENSE_MAX:
            U = sim.kron_matrices(V)
            U = U if cz is None else cz[:, None] * U  # CZ ring after the layer: diag(cz) U
            for u in U.unbind(1):
                psi = sim.apply_dense(psi, u)
            return psi
        for v in V.unbind(1):
            psi = sim.apply_shared(psi, v)
            psi = psi if cz is None else psi * cz[:, None]
        return psi

    def _state_skolik_reuploading(self, params, xt, cz) -> torch.Tensor:
        """S1.2 with RX(e) = H RZ(e) H: between two encodings the shared part is H CZ V_l H."""
        n, L, cd = self.n, self.L, self.cdtype
        col0, VH = _skolik_reupload_mats(params["theta"], cd)  # (A, n, 2) and (A, L, n, 2, 2)
        D = sim.rz_phases(torch.atan(params["lam"][:, :, :, None] * xt[:, None]), cd).unbind(1)  # L x (A, 2^n, B)
        psi = sim.kron_vectors(col0)  # (A, 2^n): V_0 |0>
        if n <= sim.DENSE_MAX:
            HC = sim.constant("hcz" if cz is not None else "hd", n, cd, xt.device)  # H^n diag(cz)
            mid, last = sim.kron_matrices(VH).split([L - 1, 1], dim=1)  # (V_l H) on every qubit
            psi = torch.matmul(psi, HC.T)[..., None]  # H^n CZ V_0|0>, (A, 2^n, 1)
            U = list(torch.matmul(HC, mid).unbind(1)) + [last[:, 0]]
            for l in range(L):
                psi = sim.apply_dense(psi * D[l], U[l])
            return psi
        H = sim.constant("h", n, self.dtype, xt.device)
        psi = psi if cz is None else psi * cz
        psi = sim.apply_shared(psi[..., None], H)
        VH = VH.unbind(1)
        for l in range(L):
            psi = sim.apply_shared(psi * D[l], VH[l])
            if l < L - 1:
                psi = psi if cz is None else psi * cz[:, None]
                psi = sim.apply_shared(psi, H)
        return psi

    def _state_uqc(self, params, xt, cz) -> torch.Tensor:
        """S1.3: per qubit RZ(2 (w.s + b)) then RY(2 phi); CZ ring between layers."""
        n, L, cd = self.n, self.L, self.cdtype
        w, b = params["w"], params["b"]
        if self.config.family == "uqc_partial":
            xs = xt.reshape(xt.shape[0], n, -1, xt.shape[-1])  # qubit q sees chunk q
            z = torch.einsum("alqj,aqjb->alqb", w, xs)
        else:
            z = torch.einsum("alqj,ajb->alqb", w, xt)
        z = z + b[..., None]  # (A, L, n, B)
        phi = params["phi"]
        cp, sp = torch.cos(phi), torch.sin(phi)
        R = torch.stack([cp, -sp, sp, cp], -1).reshape(*phi.shape, 2, 2)  # RY(2 phi), real: (A, L, n, 2, 2)
        R0, Rr = R.split([1, L - 1], dim=1)
        g = -z[:, 0].sum(1)  # first-layer RZs on |0...0>: a global phase exp(-i sum_q z_q), per sample (A, B)
        psi = sim.kron_columns(R0[:, 0]).to(cd)[..., None] * torch.complex(torch.cos(g), torch.sin(g)).to(cd)[:, None, :]
        if L > 1:
            D = sim.rz_phases(2 * z[:, 1:], cd)  # (A, L-1, 2^n, B)
            if cz is not None:
                D = D * cz[:, None]  # CZ ring before layers 1..L-1 (diagonal: commutes with the RZs)
            for d, r in zip(D.unbind(1), Rr.unbind(1)):
                psi = sim.apply_shared(psi * d, r)
        return psi

    # ------------------------------------------------------------------ outputs

    def expectations(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """<O_a> for every agent, input and observable: (A, B, actions)."""
        return self.observables.expectations(self.state(params, x))

    def rescale(self, params: dict[str, torch.Tensor], e: torch.Tensor) -> torch.Tensor:
        """Q = w_out * f(e), f of S1.4."""
        f = (e + 1) / 2 if self.config.rescaling == "skolik" else e
        return params["w_out"][:, None, :] * f

    def __call__(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Q-values (A, B, actions) of inputs x (A, B, d)."""
        return self.rescale(params, self.expectations(params, x))


def _rz_ry(b: torch.Tensor, a: torch.Tensor, cdtype: torch.dtype) -> torch.Tensor:
    """RZ(b) RY(a) per element: [[e^-ib/2 c, -e^-ib/2 s], [e^ib/2 s, e^ib/2 c]], c, s of a/2."""
    ca, sa = torch.cos(a / 2), torch.sin(a / 2)
    cb, sb = torch.cos(b / 2), torch.sin(b / 2)
    re = torch.stack([ca, -sa, sa, ca], -1) * cb[..., None]
    im = torch.stack([-ca, sa, sa, ca], -1) * sb[..., None]
    return torch.complex(re, im).to(cdtype).reshape(*re.shape[:-1], 2, 2)


def _skolik_reupload_mats(theta: torch.Tensor, cdtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """From theta (A, L+1, n, 2): V_0|0> per qubit (A, n, 2) and V_l H per qubit for l >= 1 (A, L, n, 2, 2).

    V = RZ(b) RY(a) (S1.2). V_0|0> = (e^{-ib/2} c, e^{ib/2} s); V H = cos(b/2) M - i sin(b/2) Z M with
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


def build_model(config: ModelConfig | dict) -> Model:
    """Build a :class:`Model` from a ModelConfig or the ``model:`` dict of a params YAML."""
    if isinstance(config, dict):
        config = from_dict(ModelConfig, config, "model")
    return Model(config)
