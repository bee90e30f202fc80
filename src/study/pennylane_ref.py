"""PennyLane ``default.qubit`` reference circuits, written gate by gate from docs/study.md#s1.

The independent oracle of the tests and the peer of the benchmarks; nothing
else in study imports it (PennyLane is a test/benchmark dependency). Only the
parameter names and layout of study.numerics.circuits are shared; each circuit family has
one entry in ``GATES``. Every angle may carry
leading broadcast dimensions (PennyLane parameter broadcasting), so one call
can evaluate a batch of inputs; with tensors that require grad, PennyLane's
torch backprop gives the reference gradients.
"""
from __future__ import annotations

import re
from functools import lru_cache, partial
from typing import Any, Callable, Mapping

import pennylane as qml
import torch

_PAULI = {"X": qml.PauliX, "Y": qml.PauliY, "Z": qml.PauliZ}


def _cfg(config: Any, key: str, default: Any = None):
    return config.get(key, default) if isinstance(config, Mapping) else getattr(config, key, default)


def pauli_observable(label: str):
    """``'X0Y2'`` -> PauliX(0) @ PauliY(2) (docs/study.md#s1-4)."""
    terms = re.findall(r"([XYZ])(\d+)", label)
    ops = [_PAULI[p](int(q)) for p, q in terms]
    return ops[0] if len(ops) == 1 else qml.prod(*ops)


def cz_ring(n: int) -> None:
    """docs/study.md#s1: CZ(q, q+1) for q = 0..n-2, plus CZ(n-1, 0) when n > 2."""
    for q in range(n - 1):
        qml.CZ(wires=[q, q + 1])
    if n > 2:
        qml.CZ(wires=[n - 1, 0])


def _variational(theta_l: torch.Tensor, n: int) -> None:
    for q in range(n):
        qml.RY(theta_l[..., q, 0], wires=q)
        qml.RZ(theta_l[..., q, 1], wires=q)


def _angle(encoding: str, scaled: torch.Tensor) -> torch.Tensor:
    """S1.2's encoding angle: atan(lam s), or lam s itself (``linear``)."""
    return scaled if encoding == "linear" else torch.atan(scaled)


def _skolik_baseline(encoding: str, n: int, L: int, entanglement: bool, p: Mapping[str, torch.Tensor],
                     s: torch.Tensor) -> None:
    """S1.1: RX(angle(lam s)) once, then L x (RY, RZ, CZ ring)."""
    for q in range(n):
        qml.RX(_angle(encoding, p["lam"][..., q] * s[..., q]), wires=q)
    for i in range(L):
        _variational(p["theta"][..., i, :, :], n)
        if entanglement:
            cz_ring(n)


def _skolik_reuploading(encoding: str, n: int, L: int, entanglement: bool, p: Mapping[str, torch.Tensor],
                        s: torch.Tensor) -> None:
    """S1.2, variational layer first and last (authors' code)."""
    for i in range(L):
        _variational(p["theta"][..., i, :, :], n)
        if entanglement:
            cz_ring(n)
        for q in range(n):
            qml.RX(_angle(encoding, p["lam"][..., i, q] * s[..., q]), wires=q)
    _variational(p["theta"][..., L, :, :], n)


def _uqc(partial: bool, encoding: str, n: int, L: int, entanglement: bool, p: Mapping[str, torch.Tensor],
         s: torch.Tensor) -> None:
    """S1.3: RZ(2 (w . s + b)) then RY(2 phi) per qubit; qubit q sees chunk q of s when partial."""
    d = s.shape[-1]
    for i in range(L):
        for q in range(n):
            chunk = d // n
            x = s[..., q * chunk : (q + 1) * chunk] if partial else s
            qml.RZ(2 * ((p["w"][..., i, q, :] * x).sum(-1) + p["b"][..., i, q]), wires=q)
            qml.RY(2 * p["phi"][..., i, q], wires=q)
        if entanglement and i < L - 1:
            cz_ring(n)


# One entry per circuit family of study.numerics.circuits: gates(encoding, n, L, entanglement, params, inputs).
GATES: dict[str, Callable[..., None]] = {
    "skolik_baseline": _skolik_baseline,
    "skolik_reuploading": _skolik_reuploading,
    "uqc_single": partial(_uqc, False),
    "uqc_full": partial(_uqc, False),
    "uqc_partial": partial(_uqc, True),
}


def gates(family: str, n: int, L: int, entanglement: bool, p: Mapping[str, torch.Tensor], s: torch.Tensor,
          encoding: str = "atan") -> None:
    """Queue the gates of one agent's circuit (parameters p without agent dim) on inputs s (..., d)."""
    if family not in GATES:
        raise ValueError(f"unknown family {family!r}")
    GATES[family](encoding, n, L, entanglement, p, s)


@lru_cache(maxsize=None)
def qnode(family: str, n: int, L: int, entanglement: bool, observables: tuple[str, ...], encoding: str = "atan"):
    """A cached torch/backprop QNode ``circuit(p, s) -> [<O_a>]`` of one circuit family."""
    dev = qml.device("default.qubit", wires=n)

    @qml.qnode(dev, interface="torch", diff_method="backprop")
    def circuit(p, s):
        gates(family, n, L, entanglement, p, s, encoding)
        return [qml.expval(pauli_observable(o)) for o in observables]

    return circuit


def expectations(config: Any, params: Mapping[str, torch.Tensor], k: int, s: torch.Tensor) -> torch.Tensor:
    """<O_a> (actions,) of agent k of the stacked params on one input s (d,)."""
    circuit = qnode(
        _cfg(config, "family"),
        _cfg(config, "n_qubits"),
        _cfg(config, "n_layers"),
        bool(_cfg(config, "entanglement")),
        tuple(_cfg(config, "observables")),
        _cfg(config, "encoding", "atan"),
    )
    p = {name: t[k] for name, t in params.items()}
    dtype = p["w_out"].dtype
    out = circuit(p, s.to(dtype))
    return torch.stack([torch.as_tensor(o).to(dtype) for o in out])


def q_values(config: Any, params: Mapping[str, torch.Tensor], k: int, s: torch.Tensor) -> torch.Tensor:
    """Q(s, a) = w_out[a] f(<O_a>) (docs/study.md#s1-4) for agent k on one input s (d,)."""
    e = expectations(config, params, k, s)
    f = (e + 1) / 2 if _cfg(config, "rescaling") == "skolik" else e
    return params["w_out"][k] * f
