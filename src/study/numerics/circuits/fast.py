"""The opt-in fast arithmetic (``arithmetic: fast``; docs/performance.md#the-fast-arithmetic).

``exact`` (the default) computes every circuit as study.circuits' fast paths do, in complex tensors through
autograd, and gives the committed reference bits. ``fast`` computes the same circuits with other operations:

- every layer matrix comes from a real Kronecker product, RY(a) H (or RY(a)) per qubit, gathered by one
  ``index_select`` and n - 1 contiguous products (:func:`kron_select`; broadcast outer products of 2 x 2 blocks,
  what exact builds its complex layers with, run 10 to 50x slower per element on the CPU). For the Skolik
  circuits the RZ(b) phases, the CZ ring and the H^n of the next encoding (RX(e) = H RZ(e) H) fold into it as a
  column scaling and two real matmuls; UQC's RY layers are real and applied as one real matmul on the (re, im)
  view;
- the per-sample encoding diagonals are the product of two half-register factors (:func:`rz_diagonals`):
  2 x 2^(n/2) sines and cosines per sample and layer instead of 2^n;
- the chain on the state (diagonal, layer matrix, ... for every layer) is one autograd function with a
  hand-written backward (:class:`_Chain`); autograd only builds the small layer matrices;
- above DENSE_MAX qubits the Skolik circuits run the chain on real planes (A, 2, 2^n, B) with the Kronecker
  blocks, the shared phases and the ring as separate ops.

Above DENSE_MAX qubits UQC runs study.numerics.simulator.phase_chain, the forward exact's, with the backward of
the fast arithmetic (``real_grads``: each block's gradient one real matmul instead of a complex one), and with C = 1
s' goes through a forward of its own without gradient (``Model.target_apart``), so that the backward covers half
the samples. The result differs from ``exact`` by float rounding only (tests/numerics/test_fast_arithmetic.py
bounds it against complex128).
"""
from __future__ import annotations

import math
from typing import Any

import torch

from ...base.config import field, require
from .. import simulator as sim

ARITHMETICS = ("exact", "fast")
SKOLIK = ("skolik_baseline", "skolik_reuploading")
UQC = ("uqc_single", "uqc_full", "uqc_partial")


def arithmetic_field() -> Any:
    """The ``arithmetic`` field every run config that trains circuits declares: implicit, so that at ``exact``
    no committed run's key moves, and part of a run's identity at ``fast``."""
    return field("exact", "exact: the reference bits; fast: real arithmetic with hand-written backwards, new float "
                 "bits within the tolerance of docs/performance.md#the-fast-arithmetic (a run of its own)",
                 implicit=True)


def require_arithmetic(key: str, value: Any) -> None:
    """One clear line for a value that is not an arithmetic."""
    require(value in ARITHMETICS, key, value, "must be 'exact' (the reference bits) or 'fast' (real arithmetic, "
            "new float bits within the tolerance of docs/performance.md#the-fast-arithmetic)")


def check(config: Any, key: str = "arithmetic") -> None:
    """Refuse, in one line naming the field, a model config ``fast`` does not compute (none of the paper's)."""
    require(config.family in SKOLIK + UQC, key, "fast",
            f"the fast arithmetic computes {', '.join(SKOLIK + UQC)}, not {config.family}")


def computes(family: Any) -> bool:
    """Whether this module builds the family's circuit (else UQC above DENSE_MAX qubits: its phase chain, with the
    backward of the fast arithmetic)."""
    return family.name in SKOLIK or (family.name in UQC and family.n <= sim.DENSE_MAX)


# --------------------------------------------------------------------------- the chain
#
# A program is a tuple of ops applied in order to the state x, B' = 1 until a per-sample op. Up to DENSE_MAX
# qubits the state is complex, samples last, (A, N, B'):
#   ("u", t, l)          y = U x, U = tensors[t][:, l] (A, N, N) complex (one complex bmm);
#   ("m", t, l)          y = R x, R = tensors[t][:, l] (A, N, N) real: one real bmm on the (re, im) view;
#   ("e", t, l)          y = D x, D = RZ(a_q) on every qubit, a = tensors[t][:, l] (A, n, B): the per-sample
#                        diagonals, every layer's at once, as the product of two half-register factors (2 x 2^(n/2)
#                        sines and cosines per sample instead of 2^n).
# Above, the state is real planes (A, 2, N, B'):
#   ("r", t, l, left, d) y = R on the middle axis of x viewed (A, 2, left, d, rest), R = tensors[t][:, l] (A, d, d)
#                        (l None: tensors[t] itself, (A or 1, d, d)), the same on both planes;
#   ("p", t, l)          y = exp(i phi) x, phi = tensors[t][:, l] (A, N, B or 1) (l None: tensors[t]);
#   ("s", t, None)       y = s x for real signs s = tensors[t] (A or 1, N), no gradient.


def _at(t: torch.Tensor, layer: int | None) -> torch.Tensor:
    return t if layer is None else t[:, layer]


def _real_on_complex(m: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A real matrix m (A, N, N) on a complex state x (A, N, B): one real matmul on the (re, im) view."""
    A, N, B = x.shape
    return torch.view_as_complex(torch.matmul(m, torch.view_as_real(x).reshape(A, N, 2 * B)).view(A, N, B, 2))


_TABLES: dict = {}


def _half_z(n: int, dtype, device) -> torch.Tensor:
    """-Z/2 (2^n, n): the phase of basis state b per unit angle of qubit q under RZ on every qubit (cached)."""
    key = (n, dtype, str(device))
    if key not in _TABLES:
        _TABLES[key] = (sim.constant("z", n, dtype, device) * -0.5).contiguous() if n else None
    return _TABLES[key]


def rz_diagonals(a: torch.Tensor) -> torch.Tensor:
    """exp(-i/2 sum_q a_q z_q(b)) over the basis states b: angles (..., n, B) -> (..., 2^n, B) complex, as the
    product of the diagonals of qubits [0, n/2) and [n/2, n)."""
    n = a.shape[-2]
    na = n // 2
    half = []
    for part, k in ((a[..., :na, :], na), (a[..., na:, :], n - na)):
        if k:
            phase = torch.matmul(_half_z(k, a.dtype, a.device), part)
            half.append(torch.complex(torch.cos(phase), torch.sin(phase)))
    if len(half) == 1:
        return half[0]
    da, db = half
    return (da[..., :, None, :] * db[..., None, :, :]).flatten(-3, -2)


def _forward_op(op: tuple, t: torch.Tensor, x: torch.Tensor, phases: torch.Tensor | None):
    kind = op[0]
    if kind == "u":
        return torch.matmul(t, x), None
    if kind == "m":
        return _real_on_complex(t, x.contiguous()), None
    if kind == "e":
        return x * phases, None
    A, _, N, B = x.shape
    if kind == "r":
        left, d = op[3], op[4]
        y = torch.matmul(t[:, None, None], x.reshape(A, 2, left, d, -1))
        return y.view(A, 2, N, B), None
    if kind == "p":
        c, s = torch.cos(t), torch.sin(t)
        xr, xi = x[:, 0], x[:, 1]
        return torch.stack([c * xr - s * xi, s * xr + c * xi], 1), (c, s)
    return x * t[:, None, :, None], None  # "s"


def _sum_to(g: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """g summed over the axes where ``shape`` broadcasts (size 1)."""
    dims = [i for i, (a, b) in enumerate(zip(g.shape, shape)) if b == 1 and a != 1]
    return g.sum(dims, keepdim=True) if dims else g


def _backward_complex(op: tuple, t: torch.Tensor, x: torch.Tensor, y: torch.Tensor, g: torch.Tensor, phases,
                      need: bool):
    """(gradient of x, gradient of t or None) of a complex op; g = dL/dRe + i dL/dIm, as torch's."""
    gt = None
    if op[0] == "u":
        if need:
            gt = torch.matmul(g, x.mH)
        gx = torch.matmul(t.mH, g)
    elif op[0] == "m":
        A, N, B = g.shape
        gr = torch.view_as_real(g.contiguous()).reshape(A, N, 2 * B)
        if need:
            gt = torch.matmul(gr, torch.view_as_real(x.expand(A, N, B).contiguous()).reshape(A, N, 2 * B).mT)
        gx = torch.view_as_complex(torch.matmul(t.mT, gr).view(A, N, B, 2))
    else:  # "e": dL/dphi_b = Im(g conj(y)), phi_b = -z(b) . a / 2
        if need:
            gt = torch.matmul(_half_z(t.shape[-2], t.dtype, t.device).T, (g * y.conj()).imag)
        gx = g * phases.conj()
    return _sum_to(gx, x.shape), gt


def _backward_op(op: tuple, t: torch.Tensor, x: torch.Tensor, y: torch.Tensor, g: torch.Tensor, saved, need: bool):
    """(gradient of x, gradient of t or None) of one op, g the gradient of its output y."""
    kind = op[0]
    if kind in ("u", "m", "e"):
        return _backward_complex(op, t, x, y, g, saved, need)
    A, _, N, B = g.shape
    gt = None
    if kind == "r":
        left, d = op[3], op[4]
        g5 = g.reshape(A, 2, left, d, -1)
        if need:
            gt = torch.matmul(g5, x.reshape(A, 2, left, d, -1).transpose(-1, -2)).sum((1, 2))
        gx = torch.matmul(t.transpose(-1, -2)[:, None, None], g5).view(A, 2, N, B)
    elif kind == "p":
        c, s = saved
        gr, gi = g[:, 0], g[:, 1]
        if need:
            gt = _sum_to(gi * y[:, 0] - gr * y[:, 1], t.shape)  # dL/dphi: y' = i y
        gx = torch.stack([c * gr + s * gi, c * gi - s * gr], 1)  # conj(exp(i phi)) g
    else:
        gx = g * t[:, None, :, None]
    return _sum_to(gx, x.shape), gt


class _Chain(torch.autograd.Function):
    """The program (see the section comment), with a hand-written backward."""

    @staticmethod
    def forward(ctx, program, x0, *tensors):
        # every "e" tensor's exp(i phi), all layers at once: one cosine, one sine, one complex per tensor
        phases = {i: rz_diagonals(tensors[i]) for i in {op[1] for op in program if op[0] == "e"}}
        x, states, extras = x0, [x0], []
        for op in program:
            ph = _at(phases[op[1]], op[2]) if op[0] == "e" else None
            x, extra = _forward_op(op, _at(tensors[op[1]], op[2]), x, ph)
            states.append(x)
            extras += list(extra or ())
        if any(ctx.needs_input_grad):
            ctx.program, ctx.count, ctx.keys = program, len(tensors), tuple(phases)
            ctx.save_for_backward(*tensors, *states, *(phases[k] for k in ctx.keys), *extras)
        return x

    @staticmethod
    def backward(ctx, g):
        program, count, keys = ctx.program, ctx.count, ctx.keys
        saved = ctx.saved_tensors
        n_states = len(program) + 1
        tensors, states = saved[:count], saved[count : count + n_states]
        phases = dict(zip(keys, saved[count + n_states : count + n_states + len(keys)]))
        extras = saved[count + n_states + len(keys) :]
        grads: list[torch.Tensor | None] = [None] * count
        k = len(extras)
        for j in reversed(range(len(program))):
            op = program[j]
            t, need = _at(tensors[op[1]], op[2]), ctx.needs_input_grad[2 + op[1]]
            extra = None
            if op[0] == "p":
                k -= 2
                extra = extras[k : k + 2]
            elif op[0] == "e":
                extra = _at(phases[op[1]], op[2])
            g, gt = _backward_op(op, t, states[j], states[j + 1], g, extra, need)
            if gt is not None:
                full = tensors[op[1]]
                if op[2] is None and grads[op[1]] is None:
                    grads[op[1]] = _sum_to(gt, full.shape)
                    continue
                if grads[op[1]] is None:
                    grads[op[1]] = torch.zeros_like(full)
                if op[2] is None:
                    grads[op[1]] += _sum_to(gt, full.shape)
                else:
                    grads[op[1]][:, op[2]] += gt
        return None, g if ctx.needs_input_grad[1] else None, *grads


def chain(program: tuple, x0: torch.Tensor, *tensors: torch.Tensor) -> torch.Tensor:
    """The final planes (A, 2, N, B) of ``program`` applied to x0 (A, 2, N, 1 or B)."""
    return _Chain.apply(program, x0.contiguous(), *tensors) if program else x0


# --------------------------------------------------------------------------- layer matrices


_SELECT: dict = {}


def _selection(n: int, device) -> torch.Tensor:
    """(n N^2,) indices: block q lists, for every entry (j, k) of an N x N Kronecker product, the entry
    4q + 2 j_q + k_q of the flattened per-qubit 2 x 2s (cached)."""
    key = (n, str(device))
    if key not in _SELECT:
        N = 2**n
        j, k = torch.arange(N)[:, None].expand(N, N), torch.arange(N)[None, :].expand(N, N)
        _SELECT[key] = torch.cat([(4 * q + 2 * ((j >> (n - 1 - q)) & 1) + ((k >> (n - 1 - q)) & 1)).reshape(-1)
                                  for q in range(n)]).to(device)
    return _SELECT[key]


def kron_select(m: torch.Tensor) -> torch.Tensor:
    """Dense Kronecker product of per-qubit matrices (..., n, 2, 2) -> (..., N, N), qubit 0 most significant: one
    gather of every qubit's entries, n - 1 contiguous products (no broadcasting of 2 x 2 blocks, which is slow)."""
    n, N = m.shape[-3], 2 ** m.shape[-3]
    picked = m.reshape(-1, 4 * n).index_select(1, _selection(n, m.device)).view(-1, n, N * N).unbind(1)
    out = picked[0]
    for f in picked[1:]:
        out = out * f
    return out.reshape(*m.shape[:-3], N, N)


def _rows(v: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """diag(v) m: rows scaled, v (..., N), m (..., N, N) (through the transposed view, so that nothing broadcasts
    along the last axis)."""
    return (m.mT * v[..., None, :]).mT


def _ry_h(a: torch.Tensor) -> torch.Tensor:
    """RY(a) H per element: [[p, q], [q, -p]], p = (c - s)/sqrt2, q = (c + s)/sqrt2 (c, s of a/2)."""
    c, s = torch.cos(a / 2), torch.sin(a / 2)
    p, q = (c - s) * math.sqrt(0.5), (c + s) * math.sqrt(0.5)
    return torch.stack([p, q, q, -p], -1).reshape(*a.shape, 2, 2)


def _ry(a: torch.Tensor) -> torch.Tensor:
    """RY(a) per element, real."""
    c, s = torch.cos(a / 2), torch.sin(a / 2)
    return torch.stack([c, -s, s, c], -1).reshape(*a.shape, 2, 2)


def _ring(family: Any, agents: int, dtype, device) -> torch.Tensor | None:
    """The CZ-ring signs (1, N) or per agent (A, N) (ones where an agent's ring is off), or None."""
    if not family.config.entanglement:
        return None
    cz = sim.constant("cz", family.n, dtype, device)
    if family.entangled is None:
        return cz[None]
    mask = family.entangled.to(device)
    if len(mask) != agents:
        raise ValueError(f"entanglement mask for {len(mask)} agents, parameters for {agents}")
    return torch.where(mask[:, None], cz, torch.ones_like(cz))


def layers(family: Any, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
    """The fast arithmetic's tensors of the parameters alone, each with the leading agent axis."""
    if not computes(family):
        return family.layers(params)
    if family.name in SKOLIK:
        return _skolik_layers(family, params)
    return _uqc_layers(family, params)


def _skolik_layers(family: Any, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    n, dt, theta = family.n, family.dtype, params["theta"]
    if n <= sim.DENSE_MAX:
        return _skolik_dense_layers(family, theta)
    a, b = theta.unbind(-1)  # (A, L or L+1, n)
    beta = -0.5 * torch.matmul(b, sim.constant("z", n, dt, theta.device).T)  # RZ(b) on every qubit (A, L', N)
    reup = family.name == "skolik_reuploading"
    # K per layer: RY(a) H where an encoding's H^n follows on the right (every re-uploading layer after the
    # first; the baseline's first layer, on H RZ(e) |+>), else RY(a)
    M = _ry_h(a[:, 1:]) if reup else torch.cat([_ry_h(a[:, :1]), _ry(a[:, 1:])], 1)
    cz = sim.constant("cz", n, dt, theta.device) if family.config.entanglement else None
    out: dict[str, torch.Tensor] = {}
    if reup:  # V_0 |0> = diag(e^{i beta_0}) (RY(a_0)|0>)^n, then H^n diag(cz)
        v0 = sim.kron_vectors(torch.stack([torch.cos(a[:, 0] / 2), torch.sin(a[:, 0] / 2)], -1))  # (A, N)
        x0 = torch.stack([torch.cos(beta[:, 0]) * v0, torch.sin(beta[:, 0]) * v0], 1)
        out["x0"] = _hadamard_planes((x0 if cz is None else x0 * cz)[..., None], n)  # planes (A, 2, N, 1)
        beta = beta[:, 1:]
    out.update(_kron_blocks(M, "K"))
    out["beta"] = beta[..., None]  # (A, L, N, 1): a shared phase
    return out


def _skolik_dense_layers(family: Any, theta: torch.Tensor) -> dict[str, torch.Tensor]:
    """Up to DENSE_MAX qubits: every layer's matrix between two encodings, complex (A, L, N, N), from the real
    Kronecker product K of RY(a) H (or RY(a)) and the phases beta of RZ(b): re-uploading H^n diag(cz e^{i beta}) K
    (two real matmuls), the last diag(e^{i beta}) K, and the state H^n diag(cz) V_0|0> (A, N, 1); the baseline
    diag(cz e^{i beta}) K, the first layer's K of RY(a) H (the H^n of RX(e)|0> = H^n RZ(e)|+>^n)."""
    n, dt, dev, reup = family.n, family.dtype, theta.device, family.name == "skolik_reuploading"
    a, b = theta.unbind(-1)  # (A, L', n)
    beta = -0.5 * torch.matmul(b, sim.constant("z", n, dt, dev).T)  # RZ(b) on every qubit (A, L', N)
    cb, sb = torch.cos(beta), torch.sin(beta)
    cz = sim.constant("cz", n, dt, dev) if family.config.entanglement else None
    out: dict[str, torch.Tensor] = {}
    if reup:
        v0 = sim.kron_vectors(torch.stack([torch.cos(a[:, 0] / 2), torch.sin(a[:, 0] / 2)], -1))  # RY(a_0)^n |0>
        hc = sim.constant("hcz" if cz is not None else "hd", n, dt, dev)  # H^n diag(cz)
        x0 = torch.complex(torch.matmul(cb[:, 0] * v0, hc.T), torch.matmul(sb[:, 0] * v0, hc.T))
        out["x0"] = x0[..., None]
        K = kron_select(_ry_h(a[:, 1:]))  # (A, L, N, N)
        L = K.shape[1]
        mid = torch.complex(torch.matmul(hc * cb[:, 1:L, None, :], K[:, : L - 1]),
                            torch.matmul(hc * sb[:, 1:L, None, :], K[:, : L - 1]))  # H^n diag(cz e^{i beta}) K
        last = torch.complex(_rows(cb[:, L], K[:, L - 1]), _rows(sb[:, L], K[:, L - 1]))[:, None]
        out["U"] = torch.cat([mid, last], 1)
        return out
    K = kron_select(torch.cat([_ry_h(a[:, :1]), _ry(a[:, 1:])], 1))
    if cz is not None:
        cb, sb = cb * cz, sb * cz
    out["U"] = torch.complex(_rows(cb, K), _rows(sb, K))
    return out


def _kron_blocks(M: torch.Tensor, name: str) -> dict[str, torch.Tensor]:
    """Per-qubit matrices (A, L, n, 2, 2) as Kronecker blocks ``name0``, ``name1``, ... (A, L, 2^k, 2^k)."""
    blocks = sim.kron_blocks(M.shape[-3], sim.AGENT_BLOCK)
    return {f"{name}{i}": sim.kron_matrices(M[..., s : s + k, :, :]) for i, (s, k) in enumerate(blocks)}


def _hadamard_blocks(n: int, dtype, device) -> list[torch.Tensor]:
    """H^n as Kronecker blocks (1, 2^k, 2^k) of :func:`_blocks`."""
    h = sim.constant("h", n, dtype, device)
    return [sim.kron_matrices(h[s : s + k])[None] for s, k in sim.kron_blocks(n, sim.AGENT_BLOCK)]


def _hadamard_planes(x: torch.Tensor, n: int) -> torch.Tensor:
    """H^n on planes (A, 2, N, B) with autograd (small: the shared initial state); in blocks above DENSE_MAX."""
    if n <= sim.DENSE_MAX:
        return torch.matmul(sim.constant("hd", n, x.dtype, x.device), x)
    A, _, N, B = x.shape
    for (s, k), hb in zip(sim.kron_blocks(n, sim.AGENT_BLOCK), _hadamard_blocks(n, x.dtype, x.device)):
        x = torch.matmul(hb[:, None, None], x.reshape(A, 2, 2**s, 2**k, -1)).reshape(A, 2, N, B)
    return x


def _uqc_layers(family: Any, params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """RY(2 phi) layers: layer 0 on |0...0> as planes (A, 2, N, 1), the later ones dense with the CZ ring before
    them folded in, R diag(cz) (A, L-1, N, N)."""
    phi = params["phi"]
    cp, sp = torch.cos(phi), torch.sin(phi)
    R = torch.stack([cp, -sp, sp, cp], -1).reshape(*phi.shape, 2, 2)  # (A, L, n, 2, 2)
    col = sim.kron_columns(R[:, 0])  # (A, N)
    out = {"x0": torch.complex(col, torch.zeros_like(col))[..., None]}  # (A, N, 1)
    if family.L > 1:
        Rk = kron_select(R[:, 1:])
        cz = _ring(family, phi.shape[0], family.dtype, phi.device)
        out["R"] = Rk if cz is None else Rk * cz[:, None, None, :]  # R diag(cz): columns scaled
    return out


# --------------------------------------------------------------------------- forwards


def expectations(family: Any, observables: sim.Observables, params: dict[str, torch.Tensor], x: torch.Tensor,
                 layers_: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """<O_k> (A, B, k) of inputs x (A, B, d) in the fast arithmetic; ``layers_``: :func:`layers` of params."""
    if not computes(family):
        return observables.expectations(family.state(params, x, layers_, real_grads=True))
    layers_ = layers(family, params) if layers_ is None else layers_
    if family.name in SKOLIK:
        y, zero = _skolik(family, params, x, layers_), None
    else:
        y, zero = _uqc(family, params, x, layers_)
    if not y.is_complex():  # real planes (A, 2, N, B)
        y = torch.complex(y[:, 0], y[:, 1])
    y = y.expand(*y.shape[:2], x.shape[1])  # (A, N, B)
    if observables.all_diagonal:  # |psi|^2 against the signs: (A, k, B), then samples first
        probs = torch.view_as_real(y.contiguous()).square().sum(-1)
        e = torch.matmul(observables.z_signs(probs.dtype, probs.device).T, probs).mT
    else:
        e = observables.expectations(y.mT)
    return e if zero is None else e + zero


def _skolik(family: Any, params: dict, x: torch.Tensor, lay: dict) -> torch.Tensor:
    n, N, dt, L, A = family.n, 2**family.n, family.dtype, family.L, x.shape[0]
    reup = family.name == "skolik_reuploading"
    xt = x.transpose(-1, -2)  # (A, d, B)
    if reup:
        enc = family.angle(params["lam"][:, :, :, None] * xt[:, None])  # (A, L, n, B)
    else:
        enc = family.angle(params["lam"][:, :, None] * xt)[:, None]  # (A, 1, n, B)
    if n > sim.DENSE_MAX:
        phi = torch.matmul(sim.constant("z", n, dt, x.device), enc) * -0.5  # (A, L or 1, N, B)
        if reup:
            x0 = lay["x0"]
        else:
            x0 = torch.zeros(A, 2, N, 1, dtype=dt, device=x.device)
            x0[:, 0] = 1 / math.sqrt(N)  # |+>^n: RX(e)|0> = H^n RZ(e) |+>^n, the H^n in the first layer
        return _skolik_blocks(family, phi, lay, x0)
    if reup:
        program = tuple(op for i in range(L) for op in (("e", 0, i), ("u", 1, i)))
        return chain(program, lay["x0"], enc, lay["U"])
    x0 = torch.full((A, N, 1), 1 / math.sqrt(N), dtype=family.cdtype, device=x.device)  # |+>^n
    program = (("e", 0, 0),) + tuple(("u", 1, i) for i in range(L))
    return chain(program, x0, enc, lay["U"])


def _skolik_blocks(family: Any, phi: torch.Tensor, lay: dict, x0: torch.Tensor) -> torch.Tensor:
    """Above DENSE_MAX qubits: K and H^n as real Kronecker blocks, the shared phase and the ring as diagonals."""
    n, dt, dev = family.n, family.dtype, phi.device
    blocks = sim.kron_blocks(n, sim.AGENT_BLOCK)
    count = len(blocks)
    hb = _hadamard_blocks(n, dt, dev)
    cz = sim.constant("cz", n, dt, dev)[None] if family.config.entanglement else None
    # tensors: phi, beta, the K blocks, the H blocks, cz
    tensors = [phi, lay["beta"], *(lay[f"K{i}"] for i in range(count)), *hb]
    ih, iz = 2 + count, 2 + 2 * count
    if cz is not None:
        tensors.append(cz)

    def product(t0, layer):
        return tuple(("r", t0 + i, layer, 2**s, 2**k) for i, (s, k) in enumerate(blocks))

    def had():
        return tuple(("r", ih + i, None, 2**s, 2**k) for i, (s, k) in enumerate(blocks))

    ring = (("s", iz, None),) if cz is not None else ()
    L, ops = family.L, []
    if family.name == "skolik_reuploading":
        for i in range(L):  # e_i, then K_{i+1}, beta_{i+1}, and between encodings the ring and H^n
            ops += [("p", 0, i), *product(2, i), ("p", 1, i)]
            if i < L - 1:
                ops += [*ring, *had()]
    else:  # RX(e)|0> = H^n RZ(e)|+>^n, the H^n in the first layer's K (RY(a) H)
        ops.append(("p", 0, 0))
        for i in range(L):
            ops += [*product(2, i), ("p", 1, i), *ring]
    return chain(tuple(ops), x0, *tensors)


def _uqc(family: Any, params: dict, x: torch.Tensor, lay: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """Per layer the per-sample RZ(2 z) phases and the real RY product with the ring folded in. The first layer's
    RZs act on |0...0>: a global phase, which no expectation sees; it is left out, and its parameters enter as
    zero times their angles (their gradient: exactly zero, where exact computes it as rounding noise)."""
    xt = x.transpose(-1, -2)
    z = family.encodings_samples_last(params["w"], xt) + params["b"][..., None]  # (A, L, n, B)
    zero = z[:, 0].sum(1)[..., None] * 0.0  # (A, B, 1)
    x0 = lay["x0"]
    if family.L == 1:
        return x0, zero
    program = tuple(op for i in range(family.L - 1) for op in (("e", 0, i), ("m", 1, i)))
    return chain(program, x0, 2 * z[:, 1:], lay["R"]), zero
