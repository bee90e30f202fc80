"""Batched state-vector simulator in torch (docs/study.md#s1).

A circuit is a list of layers acting on n qubits, qubit 0 the most significant
bit. Every layer carries tensors with arbitrary leading batch dimensions (for
example agents x samples) that broadcast against each other, so one call
evolves many circuits at once. The simulator knows nothing of models or RL.

Speed comes from fusion: consecutive rotation layers are multiplied into one
2x2 matrix per qubit, a product layer is applied as Kronecker blocks of up to
``BLOCK`` qubits, the CZ ring is a precomputed +-1 diagonal, and all Pauli
observables are read from one final state.

The samples-last helpers (``apply_shared``, ``rz_phases``, ...) serve circuits
whose non-diagonal gates are shared by all samples of an agent: the state is
laid out (agents..., 2^n, B) so that a shared layer is one matmul over all
samples and a per-sample RZ layer one elementwise phase (study.numerics.circuits uses them).
``phase_chain`` runs a whole RZ/CZ-then-shared-product circuit (UQC above
DENSE_MAX qubits) as one autograd function with a hand-written backward.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import torch

# Largest number of qubits fused into one Kronecker block (a 2^BLOCK square matrix per circuit);
# a layer is split into ceil(n / BLOCK) near-equal blocks (measured fastest: 3, i.e. 4 qubits as 2+2).
BLOCK = 3


@dataclass(frozen=True)
class Rotation:
    """One rotation exp(-i angle P / 2) on every qubit, P in {X, Y, Z}; angles has shape (..., n)."""

    axis: str
    angles: torch.Tensor


@dataclass(frozen=True)
class CZRing:
    """CZ(q, q+1) for q = 0..n-2, plus CZ(n-1, 0) when n > 2 (docs/study.md#s1)."""


Layer = Rotation | CZRing


# --------------------------------------------------------------------------- gates


def rotation_matrices(axis: str, angles: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """2x2 matrices of exp(-i a P / 2) for every angle: shape angles.shape + (2, 2)."""
    c = torch.cos(angles / 2).to(dtype)
    s = torch.sin(angles / 2).to(dtype)
    if axis == "x":
        m = [c, -1j * s, -1j * s, c]
    elif axis == "y":
        m = [c, -s, s, c]
    elif axis == "z":
        zero = torch.zeros_like(c)
        m = [c - 1j * s, zero, zero, c + 1j * s]
    else:
        raise ValueError(f"rotation axis must be 'x', 'y' or 'z', got {axis!r}")
    return torch.stack(m, dim=-1).reshape(*angles.shape, 2, 2)


@lru_cache(maxsize=None)
def _cz_ring_signs(n: int) -> torch.Tensor:
    """The CZ ring as a +-1 diagonal over the 2^n basis states (float64, cached)."""
    idx = torch.arange(2**n)
    bits = [(idx >> (n - 1 - q)) & 1 for q in range(n)]
    pairs = [(q, q + 1) for q in range(n - 1)] + ([(n - 1, 0)] if n > 2 else [])
    sign = torch.ones(2**n, dtype=torch.float64)
    for a, b in pairs:
        sign = sign * (1 - 2 * (bits[a] & bits[b]))
    return sign


def cz_ring_signs(n: int, dtype: torch.dtype, device: torch.device | str) -> torch.Tensor:
    """+-1 diagonal of the CZ ring on n qubits, in the state's dtype and device."""
    return _cz_ring_signs(n).to(device=device, dtype=dtype)


def _kron_vectors(vectors: torch.Tensor) -> torch.Tensor:
    """Kronecker product over the qubit axis: (..., k, 2) -> (..., 2^k), qubit 0 most significant."""
    vs = vectors.unbind(-2)
    out = vs[0]
    for v in vs[1:]:
        out = (out[..., :, None] * v[..., None, :]).flatten(-2)
    return out


def _kron_list(mats: Sequence[torch.Tensor]) -> torch.Tensor:
    """Kronecker product of a list of (..., 2, 2) matrices -> (..., 2^k, 2^k), first factor most significant."""
    out = mats[0]
    for m in mats[1:]:
        d = out.shape[-1] * 2
        out = (out[..., :, None, :, None] * m[..., None, :, None, :]).reshape(*out.shape[:-2], d, d)
    return out


def _kron_matrices(mats: torch.Tensor) -> torch.Tensor:
    """Kronecker product over the qubit axis: (..., k, 2, 2) -> (..., 2^k, 2^k)."""
    return _kron_list(mats.unbind(-3))


def kron_blocks(n: int, size: int) -> tuple[tuple[int, int], ...]:
    """(first qubit, size) of ceil(n / size) contiguous qubit blocks of near-equal size (differing by at most one)."""
    count = -(-n // size)
    sizes = [n // count + (i < n % count) for i in range(count)]
    return tuple((sum(sizes[:i]), k) for i, k in enumerate(sizes))


def _apply_blocks(state: torch.Tensor, n: int, blocks: Sequence[tuple[int, int, torch.Tensor]]) -> torch.Tensor:
    """Apply Kronecker blocks (start, k, matrix (..., 2^k, 2^k)) covering all n qubits to state (..., 2^n)."""
    for start, k, block in blocks:
        left, right = 2**start, 2 ** (n - start - k)
        lead = state.shape[:-1]
        if right == 1:  # last qubits: psi (left, 2^k) @ block^T
            psi = torch.matmul(state.reshape(*lead, left, 2**k), block.transpose(-1, -2))
        elif left == 1:  # first qubits: block @ psi (2^k, right)
            psi = torch.matmul(block, state.reshape(*lead, 2**k, right))
        else:  # middle qubits: broadcast the block over the left qubits
            psi = torch.matmul(block[..., None, :, :], state.reshape(*lead, left, 2**k, right))
        state = psi.reshape(*psi.shape[: -3 if left > 1 and right > 1 else -2], 2**n)
    return state


def apply_product(state: torch.Tensor, mats: torch.Tensor) -> torch.Tensor:
    """Apply one single-qubit matrix per qubit, mats (..., n, 2, 2), to state (..., 2^n)."""
    n = mats.shape[-3]
    per_qubit = mats.unbind(-3)
    blocks = [(start, k, _kron_list(per_qubit[start : start + k])) for start, k in kron_blocks(n, BLOCK)]
    return _apply_blocks(state, n, blocks)


# --------------------------------------------------------------------------- circuits


def fuse(layers: Sequence[Layer], dtype: torch.dtype) -> list[torch.Tensor | CZRing]:
    """Multiply runs of consecutive rotations into one (..., n, 2, 2) matrix per qubit."""
    fused: list[torch.Tensor | CZRing] = []
    for layer in layers:
        if isinstance(layer, CZRing):
            fused.append(layer)
            continue
        m = rotation_matrices(layer.axis, layer.angles, dtype)
        if fused and isinstance(fused[-1], torch.Tensor):
            fused[-1] = torch.matmul(m, fused[-1])  # later gate acts after: M_new @ M_old
        else:
            fused.append(m)
    return fused


def evolve(
    n: int,
    layers: Sequence[Layer],
    dtype: torch.dtype = torch.complex64,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Final state (..., 2^n) of the circuit applied to |0...0>."""
    fused = fuse(layers, dtype)
    if device is None:
        device = next((f.device for f in fused if isinstance(f, torch.Tensor)), torch.device("cpu"))
    state: torch.Tensor | None = None
    for op in fused:
        if isinstance(op, CZRing):
            if state is None:  # CZ on |0...0> does nothing
                continue
            state = state * cz_ring_signs(n, state.real.dtype, device)
        elif state is None:
            # First product layer on |0...0>: the state is the Kronecker product of first columns.
            state = _kron_vectors(op[..., :, 0])
        else:
            state = apply_product(state, op)
    if state is None:
        state = torch.zeros(2**n, dtype=dtype, device=device)
        state[0] = 1
    return state


# --------------------------------------------------------------------------- samples-last form
#
# Circuits whose non-diagonal gates are shared by all samples of an agent (the variational
# layers of docs/study.md#s1-1 to #s1-3) and whose per-sample gates are diagonal (RZ encodings; RX = H RZ H)
# run fastest with the state laid out as (agents..., 2^n, B): a shared product is then one
# matmul against all B samples, and a per-sample diagonal is one elementwise multiply.

# Up to this many qubits a shared product is applied as one dense 2^n x 2^n matrix per agent.
DENSE_MAX = 4
# Above DENSE_MAX, shared products are applied in Kronecker blocks of up to this many qubits.
AGENT_BLOCK = 4


@lru_cache(maxsize=None)
def _z_table(n: int) -> torch.Tensor:
    """(2^n, n) table of 1 - 2 b_q: the eigenvalue of Z_q on basis state b (float64, cached)."""
    idx = torch.arange(2**n)
    return torch.stack([1 - 2 * ((idx >> (n - 1 - q)) & 1) for q in range(n)], dim=-1).to(torch.float64)


@lru_cache(maxsize=None)
def _hadamards(n: int) -> torch.Tensor:
    """H on every qubit, (n, 2, 2) float64."""
    return (torch.tensor([[1.0, 1.0], [1.0, -1.0]], dtype=torch.float64) / math.sqrt(2)).expand(n, 2, 2)


# Read-only tables, keyed by everything they depend on (table, n, dtype, device): each is a pure function of
# its key, so none is ever invalidated; the tensors are never written to (callers multiply, never assign).
_CONST: dict = {}
_TABLES = {
    "z": _z_table,
    "cz": _cz_ring_signs,
    "h": _hadamards,
    "hd": lambda n: _kron_matrices(_hadamards(n)),
    "hcz": lambda n: _kron_matrices(_hadamards(n)) * _cz_ring_signs(n),  # H^n diag(cz)
}


def constant(name: str, n: int, dtype: torch.dtype, device: torch.device | str) -> torch.Tensor:
    """Cached tables in dtype/device: ``z`` (2^n, n) Z eigenvalues, ``cz`` (2^n,) CZ-ring signs,
    ``h`` (n, 2, 2) Hadamards, ``hd`` dense H^n, ``hcz`` dense H^n diag(cz)."""
    key = (name, n, dtype, str(device))
    if key not in _CONST:
        base = _TABLES[name](n)
        _CONST[key] = base.to(device=device, dtype=dtype).contiguous()
    return _CONST[key]


class _UnitPhase(torch.autograd.Function):
    """exp(i phase) for real phase, keeping cos and sin for the backward (no recomputation)."""

    @staticmethod
    def forward(ctx, phase):
        c, s = torch.cos(phase), torch.sin(phase)
        ctx.save_for_backward(c, s)
        return torch.complex(c, s)

    @staticmethod
    def backward(ctx, g):
        c, s = ctx.saved_tensors
        return g.imag * c - g.real * s  # dL/dphase = dL/dRe (-sin) + dL/dIm cos


def rz_phases(angles: torch.Tensor, cdtype: torch.dtype) -> torch.Tensor:
    """Diagonal of RZ(angles_q) on every qubit, samples last: angles (..., n, B) -> (..., 2^n, B) complex.

    RZ(a) = diag(e^{-ia/2}, e^{ia/2}), so basis state b gets exp(-i/2 sum_q a_q (1 - 2 b_q)).
    """
    n = angles.shape[-2]
    phase = torch.matmul(constant("z", n, angles.dtype, angles.device), angles) * -0.5
    return _UnitPhase.apply(phase).to(cdtype)


def kron_vectors(vectors: torch.Tensor) -> torch.Tensor:
    """Product state of one 2-vector per qubit: (..., n, 2) -> (..., 2^n), qubit 0 most significant."""
    return _kron_vectors(vectors)


def kron_columns(mats: torch.Tensor) -> torch.Tensor:
    """The product of per-qubit matrices (..., n, 2, 2) applied to |0...0>: (..., 2^n)."""
    return _kron_vectors(mats[..., :, 0])


def kron_matrices(mats: torch.Tensor) -> torch.Tensor:
    """Dense Kronecker product over the qubit axis: (..., n, 2, 2) -> (..., 2^n, 2^n), qubit 0 most significant."""
    return _kron_matrices(mats)


def _matmul_samples(m: torch.Tensor, state: torch.Tensor, left: int, d: int) -> torch.Tensor:
    """m (agents..., d, d) on the middle axis of state (agents..., 2^n, B) viewed as (agents..., left, d, rest)."""
    lead = state.dim() - 2
    real_view = state.is_complex() and not m.is_complex()  # real matrix: one real matmul on (re, im), half the work
    x = torch.view_as_real(state) if real_view else state
    x = x.reshape(*state.shape[:lead], left, d, -1)
    if left == 1:
        out = torch.matmul(m, x[..., 0, :, :])
    elif x.shape[-1] >= d:  # broadcasting m over the left qubits costs less than the state
        out = torch.matmul(m[..., None, :, :], x)
    else:  # few columns: fold the left qubits into the rows of one matmul, x^T m^T
        out = torch.matmul(x.transpose(-1, -2).reshape(*x.shape[:-3], -1, d), m.transpose(-1, -2))
        out = out.reshape(*out.shape[:-2], left, x.shape[-1], d).transpose(-1, -2)
    out = out.reshape(*out.shape[: -2 if left == 1 else -3], *state.shape[-2:], *((2,) if real_view else ()))
    return torch.view_as_complex(out) if real_view else out


def apply_shared(state: torch.Tensor, mats: torch.Tensor) -> torch.Tensor:
    """Apply one 2x2 per qubit, shared by all samples: state (agents..., 2^n, B), mats (agents..., n, 2, 2).

    mats may be real (then state stays complex and the real/imaginary parts are transformed together).
    """
    n = mats.shape[-3]
    if n <= DENSE_MAX:
        return _matmul_samples(_kron_matrices(mats), state, 1, 2**n)
    per_qubit = mats.unbind(-3)
    for start, k in kron_blocks(n, AGENT_BLOCK):
        state = _matmul_samples(_kron_list(per_qubit[start : start + k]), state, 2**start, 2**k)
    return state


def apply_dense(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Apply a dense matrix u (agents..., 2^n, 2^n), shared by all samples, to state (agents..., 2^n, B)."""
    return _matmul_samples(u, state, 1, u.shape[-1])


# --------------------------------------------------------------------------- phase chains
#
# A chain psi_l = P_l (D_l * psi_{l-1}), l = 1..L', alternates a per-sample diagonal D_l (RZ(a_lq) on every
# qubit, optionally the CZ ring) with a real product P_l shared by an agent's samples (the RY layers of UQC).
# It runs as one autograd function, samples last, with the work on the 2^n x B state cut to the minimum:
# - D_l is applied as two in-place broadcast products with small factors, qubits [0, na) and [na, n), 2^(n/2)
#   phases per sample each; the CZ ring's two pairs that cross the halves ride on the first factor, which also
#   depends on the bits b_na and b_{n-1} (so no sines or cosines over the 2^n basis states, no sign pass);
# - the backward needs, per layer, one product Im(g conj(y)) reduced by one small matmul against the Z table
#   (the angle gradients) and the same two in-place products with conj(D_l) (the state gradient), besides the
#   matmuls; it carries conj(g), so nothing is conjugated on the 2^n x B state.
# The 12-qubit Acrobot step (10 agents, batch 32, one thread) runs in about 1.9x its matmul time this way
# (3.2x gate by gate; 197 ms instead of 376 ms of CPU time here); the rest is these elementwise passes,
# which eager torch cannot fuse.


# On the CPU a chain runs in agent slices whose states total about this many bytes (measured fastest at n = 12,
# batch 32: 4 MiB, 4 agents of 1 MiB, about 15% faster than all 10 agents at once: the slice stays in cache).
CHAIN_BYTES = 4 * 2**20


def _halves(n: int) -> tuple[int, int]:
    """Sizes (na, nb) of the two qubit halves whose phases multiply into a chain's diagonal."""
    return n // 2, n - n // 2


def _pair_signs(k: int, pairs: Sequence[tuple[int, int]]) -> torch.Tensor:
    """+-1 diagonal over 2^k basis states of CZ on each pair (float64)."""
    idx = torch.arange(2**k)
    bits = [(idx >> (k - 1 - q)) & 1 for q in range(k)]
    sign = torch.ones(2**k, dtype=torch.float64)
    for a, b in pairs:
        sign = sign * (1 - 2 * (bits[a] & bits[b]))
    return sign


@lru_cache(maxsize=None)
def _ring_factors(n: int, ring: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """The CZ ring on n >= 3 qubits (or ones) as sa (2^na, 2, 2) times sb (2^nb,) (float64).

    sa[b_a, c1, c2] holds the pairs inside qubits [0, na) and the two that cross the halves, (na-1, na) and
    (n-1, 0), where c1 = b_na and c2 = b_{n-1}; sb the pairs inside [na, n).
    """
    na, nb = _halves(n)
    if not ring:
        return torch.ones(2**na, 2, 2, dtype=torch.float64), torch.ones(2**nb, dtype=torch.float64)
    ia, c = torch.arange(2**na), torch.arange(2)
    first, last = ((ia >> (na - 1)) & 1)[:, None, None], (ia & 1)[:, None, None]
    cross = (1 - 2 * (last & c[None, :, None])) * (1 - 2 * (first & c[None, None, :]))
    inner = lambda k: _pair_signs(k, [(q, q + 1) for q in range(k - 1)])  # noqa: E731
    return inner(na)[:, None, None] * cross, inner(nb)


def _chain_tables(n: int, ring: bool, dtype: torch.dtype, device) -> tuple[torch.Tensor, ...]:
    """Cached: -Z/2 tables of both halves, the ring factors sa, sb, and [Z | 1] (2^n, n+1) for the backward."""
    key = ("chain", n, ring, dtype, str(device))
    if key not in _CONST:
        na, nb = _halves(n)
        sa, sb = _ring_factors(n, ring)
        zg = torch.cat([_z_table(n), torch.ones(2**n, 1, dtype=torch.float64)], dim=1)
        tabs = (-0.5 * _z_table(na), -0.5 * _z_table(nb), sa, sb, zg)
        _CONST[key] = tuple(t.to(device=device, dtype=dtype).contiguous() for t in tabs)
    return _CONST[key]


def _chain_factors(n: int, ring: bool, angles: torch.Tensor, phase0: torch.Tensor, cdtype: torch.dtype):
    """Both factors of every diagonal: (A, L', 2^na, 2, 1, 2, B) and (A, L', 1, 2, 2^(nb-2), 2, B), complex.

    Layer l's diagonal, viewed (A, 2^na, 2, 2^(nb-2), 2, B), is their product; phase0 (A, B) is a global phase
    exp(i phase0) in the first layer.
    """
    A, Lp, _, B = angles.shape
    na, nb = _halves(n)
    za, zb, sa, sb, _ = _chain_tables(n, ring, angles.dtype, angles.device)
    ta = torch.matmul(za, angles[:, :, :na])  # (A, L', 2^na, B)
    tb = torch.matmul(zb, angles[:, :, na:])
    tb[:, 0] += phase0[:, None, :]
    fa = torch.polar(torch.ones_like(ta), ta).to(cdtype)[:, :, :, None, None, :] * sa[..., None]
    fb = torch.polar(torch.ones_like(tb), tb).to(cdtype) * sb[:, None]
    return fa.unsqueeze(-3), fb.view(A, Lp, 1, 2, 2 ** (nb - 2), 2, B)


def _block_grad(c: torch.Tensor, h: torch.Tensor, left: int, d: int, real_grads: bool) -> torch.Tensor:
    """Gradient (A, d, d) of a real block m applied by _matmul_samples(m, h, left, d). c is the conjugate of the
    output's gradient: Re sum conj(grad) conj(h)^T = Re sum c h^T, one complex matmul (no conjugate copies); with
    ``real_grads`` c is the gradient itself: Re(c conj(h)^T) = c_re h_re^T + c_im h_im^T, one real matmul on the
    (re, im) views, half the work."""
    A = c.shape[0]
    if real_grads:
        c, h = torch.view_as_real(c), torch.view_as_real(h)
    c4, h4 = c.reshape(A, left, d, -1), h.reshape(A, left, d, -1)
    if left == 1:
        out = torch.matmul(c4[:, 0], h4[:, 0].transpose(-1, -2))
    else:
        out = torch.matmul(c4, h4.transpose(-1, -2)).sum(1)
    return out if real_grads else out.real


class _PhaseChain(torch.autograd.Function):
    """The chain of :func:`phase_chain` with a hand-written backward (see the section comment).

    The backward carries c = conj(grad), so that neither it nor the saved states need a conjugate copy:
    the matmuls are real, c_x = D c_y, and the angle gradient Im(grad conj(y)) is -Im(c y). With ``real_grads``
    (the fast arithmetic) it carries grad itself: grad_x = conj(D) grad_y, and each block's gradient is one real
    matmul on the (re, im) views.
    """

    @staticmethod
    def forward(ctx, spec, x0, angles, phase0, *mats):
        n, ring, blocks, _ = spec
        A, Lp, _, B = angles.shape
        fa, fb = _chain_factors(n, ring, angles, phase0, mats[0].dtype.to_complex())
        save = any(ctx.needs_input_grad)
        shape = (A, 2 ** _halves(n)[0], 2, -1, 2, B)  # the state as the factors see it
        x, inputs = x0.reshape(*shape[:-1], x0.shape[-1]) * fa[:, 0], []
        for layer in range(Lp):
            # Two in-place broadcast products (x is new: x0 * fa above, later the last matmul's output).
            x = (x if layer == 0 else x.view(shape).mul_(fa[:, layer])).mul_(fb[:, layer]).view(A, -1, B)
            for (start, k), m in zip(blocks, mats[layer * len(blocks) : (layer + 1) * len(blocks)]):
                if save:
                    inputs.append(x)
                x = _matmul_samples(m, x, 2**start, 2**k)
        if save:
            ctx.spec, ctx.x0_shape, ctx.x0_real = spec, x0.shape, not x0.is_complex()
            ctx.save_for_backward(*mats, *inputs, fa, fb)
        return x

    @staticmethod
    def backward(ctx, g):
        n, ring, blocks, real_grads = ctx.spec
        saved, nb = ctx.saved_tensors, len(blocks)
        Lp = (len(saved) - 2) // (2 * nb)
        mats, inputs, (fa, fb) = saved[: Lp * nb], saved[Lp * nb : 2 * Lp * nb], saved[2 * Lp * nb :]
        A, N, B = g.shape
        shape = (A, 2 ** _halves(n)[0], 2, -1, 2, B)
        zg = _chain_tables(n, ring, mats[0].dtype, g.device)[4]
        if real_grads:  # g itself (one copy where it comes as a conjugate view); conj(D) from the small factors
            c, fa, fb = g.resolve_conj(), fa.conj().resolve_conj(), fb.conj().resolve_conj()
        else:
            c = g.conj().resolve_conj()
        g_mats: list[torch.Tensor | None] = [None] * len(mats)
        g_angles = []
        for layer in reversed(range(Lp)):
            for j in reversed(range(nb)):
                i, (start, k) = layer * nb + j, blocks[j]
                if ctx.needs_input_grad[4 + i]:
                    g_mats[i] = _block_grad(c, inputs[i], 2**start, 2**k, real_grads)
                c = _matmul_samples(mats[i].transpose(-1, -2), c, 2**start, 2**k)
            if real_grads:  # dL/dphi = Im(g conj(y)) on the two planes, summed against [Z | 1]: (A, n+1, B)
                y, cr = torch.view_as_real(inputs[layer * nb]), torch.view_as_real(c)
                g_angles.append(torch.matmul(zg.T, cr[..., 1] * y[..., 0] - cr[..., 0] * y[..., 1]))
            else:
                t = torch.view_as_real(c * inputs[layer * nb]).view(A, N, 2 * B)
                g_angles.append(torch.matmul(zg.T, t)[..., 1::2])  # -dL/dtheta summed against [Z | 1]: (A, n+1, B)
            c = c.view(shape).mul_(fa[:, layer]).mul_(fb[:, layer]).view(A, N, B)
        g_angles.reverse()
        dtheta = torch.stack(g_angles, dim=1)  # (A, L', n+1, B)
        if not real_grads:
            dtheta.neg_()
        if ctx.x0_shape[-1] == 1 and B > 1:
            c = c.sum(-1, keepdim=True)
        g_x0 = c.real if ctx.x0_real else c if real_grads else c.conj()
        return None, g_x0, -0.5 * dtheta[:, :, :n], dtheta[:, 0, n], *g_mats


def phase_chain(
    x0: torch.Tensor, angles: torch.Tensor, phase0: torch.Tensor, mats: torch.Tensor, ring: bool,
    real_grads: bool = False,
) -> torch.Tensor:
    """psi_l = P_l (D_l psi_{l-1}) for l = 1..L', samples last: the final state (A, 2^n, B), complex.

    x0 (A, 2^n, 1 or B), real or complex; angles (A, L', n, B): D_l = RZ(angles[:, l, q]) on every qubit q,
    preceded by the CZ ring when ring is set, and times exp(i phase0) (phase0 (A, B)) in the first layer;
    mats (A, L', n, 2, 2) real: P_l is one 2x2 per qubit, applied in blocks of up to AGENT_BLOCK qubits.
    Needs n >= 3. Agents are independent, so on the CPU they run in slices of about CHAIN_BYTES of state.
    ``real_grads`` (the fast arithmetic, docs/performance.md#the-fast-arithmetic): the backward carries the gradient
    itself instead of its conjugate, so that each block's gradient is one real matmul (:func:`_block_grad`), half
    the work of the complex one; other float bits.
    """
    n, Lp = angles.shape[-2], angles.shape[1]
    blocks = kron_blocks(n, AGENT_BLOCK)
    per_qubit = mats.unbind(-3)
    kron = [_kron_list([q[:, layer] for q in per_qubit[s : s + k]]) for layer in range(Lp) for s, k in blocks]
    spec, (A, B) = (n, ring, blocks, real_grads), phase0.shape
    step = A if angles.is_cuda else max(1, CHAIN_BYTES // (2**n * B * 2 * angles.element_size()))
    if step >= A:
        return _PhaseChain.apply(spec, x0, angles, phase0, *kron)
    cut = lambda t, a: t[a : a + step]  # noqa: E731
    parts = [_PhaseChain.apply(spec, cut(x0, a), cut(angles, a), cut(phase0, a), *(cut(m, a) for m in kron))
             for a in range(0, A, step)]
    return torch.cat(parts)


# --------------------------------------------------------------------------- observables

_TERM = re.compile(r"([XYZ])(\d+)")


@dataclass(frozen=True)
class PauliString:
    """A product of Pauli operators, e.g. ``Z0Z1`` or ``X0X1X2``, on distinct qubits."""

    label: str
    ops: tuple[tuple[str, int], ...]

    @property
    def qubits(self) -> tuple[int, ...]:
        return tuple(q for _, q in self.ops)

    @property
    def diagonal(self) -> bool:
        return all(p == "Z" for p, _ in self.ops)


def parse_pauli(label: str, n: int | None = None) -> PauliString:
    """Parse ``'Z0Z1'``-style labels; with n given, every qubit index must be < n."""
    if not isinstance(label, str) or not label or _TERM.sub("", label) != "":
        raise ValueError(f"observable {label!r} is not a Pauli string like 'Z0Z1' or 'X0X1X2'")
    ops = tuple((p, int(q)) for p, q in _TERM.findall(label))
    qubits = [q for _, q in ops]
    if len(set(qubits)) != len(qubits):
        raise ValueError(f"observable {label!r} names a qubit twice")
    if n is not None and max(qubits) >= n:
        raise ValueError(f"observable {label!r} acts on qubit {max(qubits)} but the circuit has n_qubits={n}")
    return PauliString(label, ops)


class Observables:
    """A fixed list of Pauli strings on n qubits, measured together from one state."""

    def __init__(self, labels: Sequence[str], n: int):
        if len(labels) == 0:
            raise ValueError("observables must list at least one Pauli string")
        self.n = n
        self.paulis = [parse_pauli(lab, n) for lab in labels]
        idx = torch.arange(2**n)
        bit = lambda q: (idx >> (n - 1 - q)) & 1  # noqa: E731
        # Every Pauli string maps |b> to phase(b) |b xor mask>.
        flips, phases = [], []
        for p in self.paulis:
            mask = 0
            phase = torch.ones(2**n, dtype=torch.complex128)
            for op, q in p.ops:
                sign = 1 - 2 * bit(q)
                if op in "XY":
                    mask |= 1 << (n - 1 - q)
                if op == "Z":
                    phase = phase * sign
                elif op == "Y":  # Y|0> = i|1>, Y|1> = -i|0>
                    phase = phase * (1j * sign)
            flips.append(idx ^ mask)
            phases.append(phase)
        self._flip = torch.stack(flips)  # (k, 2^n)
        self._phase = torch.stack(phases)  # (k, 2^n)
        self.all_diagonal = all(p.diagonal for p in self.paulis)
        self._cache: dict = {}

    @property
    def labels(self) -> list[str]:
        return [p.label for p in self.paulis]

    def __len__(self) -> int:
        return len(self.paulis)

    def _tables(self, dtype: torch.dtype, device: torch.device):
        key = (dtype, device)
        if key not in self._cache:
            real = torch.empty((), dtype=dtype).real.dtype
            self._cache[key] = (
                self._phase.real.T.to(device=device, dtype=real).contiguous(),  # (2^n, k) Z signs
                self._flip.to(device),
                self._phase.to(device=device, dtype=dtype),
            )
        return self._cache[key]

    def z_signs(self, dtype: torch.dtype, device: torch.device | str) -> torch.Tensor:
        """(2^n, k) real: every string's eigenvalues; for all-Z strings, |psi|^2 @ z_signs are the expectations."""
        key = ("z", dtype, str(device))
        if key not in self._cache:
            self._cache[key] = self._phase.real.T.to(device=device, dtype=dtype).contiguous()
        return self._cache[key]

    def expectations(self, state: torch.Tensor) -> torch.Tensor:
        """<psi|P_k|psi> for every string k: (..., 2^n) -> (..., k), real."""
        signs, flip, phase = self._tables(state.dtype, state.device)
        if self.all_diagonal and self.n <= DENSE_MAX:  # small states: fewer, cheaper calls
            return (state.real**2 + state.imag**2) @ signs
        if self.all_diagonal:
            return _DiagonalExpectations.apply(state, signs)
        # sum_b conj(psi[b ^ mask]) phase(b) psi[b], all strings at once.
        flipped = state[..., flip]  # (..., k, 2^n)
        return (flipped.conj() * phase * state[..., None, :]).sum(-1).real


class _DiagonalExpectations(torch.autograd.Function):
    """|psi|^2 @ signs for Z strings, (..., 2^n) -> (..., k), in the state's memory layout.

    A samples-last state (a transposed view of (..., 2^n, B)) is squared in place of layout and contracted
    with one matmul; the backward is 2 psi (signs @ grad), one real multiply on the state.
    """

    @staticmethod
    def forward(ctx, state, signs):
        samples_last = state.dim() >= 2 and state.stride(-1) != 1 and state.transpose(-1, -2).is_contiguous()
        base = state.transpose(-1, -2) if samples_last else state  # (..., 2^n, B) or (..., 2^n)
        sq = torch.view_as_real(base).square()
        if samples_last:
            e = torch.matmul(signs.T, sq.flatten(-2))  # (..., k, 2B): real and imaginary halves
            e = e.view(*e.shape[:-1], -1, 2).sum(-1).transpose(-1, -2)
        else:
            e = sq.sum(-1) @ signs
        ctx.samples_last = samples_last
        ctx.save_for_backward(base, signs)
        return e

    @staticmethod
    def backward(ctx, g):
        base, signs = ctx.saved_tensors
        if ctx.samples_last:
            # 2 w psi as the conjugate view of 2 w conj(psi): one pass, and a consumer that works on the
            # conjugate gradient (phase_chain) then needs no copy. w = signs @ g carries the signs (+, -).
            gt = g.transpose(-1, -2)
            w = torch.matmul(signs, torch.stack([gt, -gt], dim=-1).flatten(-2).mul_(2))  # (..., 2^n, 2B)
            grad = torch.view_as_complex(torch.view_as_real(base) * w.view(*w.shape[:-1], -1, 2)).conj()
            return grad.transpose(-1, -2), None
        w = torch.matmul(2 * g, signs.T)
        return torch.view_as_complex(torch.view_as_real(base) * w[..., None]), None


def expectations(
    n: int,
    layers: Sequence[Layer],
    observables: Observables,
    dtype: torch.dtype = torch.complex64,
) -> torch.Tensor:
    """Evolve |0...0> through the layers and return every observable: shape (..., k)."""
    return observables.expectations(evolve(n, layers, dtype))


# --------------------------------------------------------------------------- parameter shift


def parameter_shift(
    n: int,
    layers: Sequence[Layer],
    observables: Observables,
    dtype: torch.dtype = torch.complex64,
) -> list[torch.Tensor | None]:
    """d<O_k>/d angle by the two-term shift rule, one tensor (..., n, k) per rotation layer.

    Each rotation exp(-i a P/2) has eigenvalues +-1/2, so d f/d a = (f(a + pi/2) - f(a - pi/2)) / 2
    exactly. Independent of autograd; CZ layers get None.
    """
    layers = [
        Rotation(layer.axis, layer.angles.detach()) if isinstance(layer, Rotation) else layer
        for layer in layers
    ]
    grads: list[torch.Tensor | None] = []
    for i, layer in enumerate(layers):
        if not isinstance(layer, Rotation):
            grads.append(None)
            continue
        per_qubit = []
        for q in range(n):
            values = []
            for shift in (math.pi / 2, -math.pi / 2):
                angles = layer.angles.clone()
                angles[..., q] = angles[..., q] + shift
                shifted = list(layers)
                shifted[i] = Rotation(layer.axis, angles)
                values.append(expectations(n, shifted, observables, dtype))
            per_qubit.append((values[0] - values[1]) / 2)
        grads.append(torch.stack(per_qubit, dim=-2))
    return grads
