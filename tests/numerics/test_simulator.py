"""study.numerics.simulator: analytic cases, observables, norm, precision and the
parameter-shift rule (docs/study.md#s1)."""
from __future__ import annotations

import math
from functools import reduce

import pytest
import torch

from study.numerics.models import build_model
from study.numerics.simulator import (
    CZRing,
    Observables,
    Rotation,
    apply_product,
    evolve,
    expectations,
    parameter_shift,
    parse_pauli,
    rotation_matrices,
)

I2 = torch.eye(2, dtype=torch.complex128)
PAULI = {
    "I": I2,
    "X": torch.tensor([[0, 1], [1, 0]], dtype=torch.complex128),
    "Y": torch.tensor([[0, -1j], [1j, 0]], dtype=torch.complex128),
    "Z": torch.tensor([[1, 0], [0, -1]], dtype=torch.complex128),
}


def dense_pauli(label: str, n: int) -> torch.Tensor:
    """The 2^n x 2^n matrix of a Pauli string, qubit 0 the most significant (leftmost) factor."""
    factors = ["I"] * n
    for p, q in parse_pauli(label, n).ops:
        factors[q] = p
    return reduce(torch.kron, [PAULI[f] for f in factors])


def random_state(shape, n, gen, dtype=torch.complex128):
    re, im = (torch.randn((*shape, 2**n), generator=gen, dtype=torch.float64) for _ in range(2))
    psi = re + 1j * im
    return (psi / psi.norm(dim=-1, keepdim=True)).to(dtype)


# --------------------------------------------------------------------------- analytic cases


def test_rx_then_z_is_cos_and_y_is_minus_sin():
    x = torch.linspace(-4, 4, 17, dtype=torch.float64)[:, None]
    obs = Observables(["Z0", "Y0", "X0"], 1)
    e = expectations(1, [Rotation("x", x)], obs, torch.complex128)
    torch.testing.assert_close(e[:, 0], torch.cos(x[:, 0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(e[:, 1], -torch.sin(x[:, 0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(e[:, 2], torch.zeros(17, dtype=torch.float64), atol=1e-12, rtol=0)


def test_ry_then_x_is_sin_and_rz_only_rotates_phase():
    a = torch.tensor([[0.3], [1.2], [-2.5]], dtype=torch.float64)
    obs = Observables(["Z0", "X0", "Y0"], 1)
    e = expectations(1, [Rotation("y", a)], obs, torch.complex128)
    torch.testing.assert_close(e[:, 0], torch.cos(a[:, 0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(e[:, 1], torch.sin(a[:, 0]), atol=1e-12, rtol=0)
    # RY(pi/2) makes |+>; RZ(b) then gives <X> = cos b, <Y> = sin b.
    b = a
    e = expectations(1, [Rotation("y", torch.full_like(a, math.pi / 2)), Rotation("z", b)], obs, torch.complex128)
    torch.testing.assert_close(e[:, 1], torch.cos(b[:, 0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(e[:, 2], torch.sin(b[:, 0]), atol=1e-12, rtol=0)


def test_rotation_matrices_are_the_exponentials():
    a = torch.tensor([0.0, 0.7, -1.9, 3.1], dtype=torch.float64)
    for axis in "xyz":
        m = rotation_matrices(axis, a, torch.complex128)
        P = PAULI[axis.upper()]
        for i, ai in enumerate(a):
            ref = torch.matrix_exp(-0.5j * ai * P)
            torch.testing.assert_close(m[i], ref, atol=1e-12, rtol=0)
    with pytest.raises(ValueError):
        rotation_matrices("w", a, torch.complex128)


def plus_state_through_ring(n: int) -> torch.Tensor:
    layers = [Rotation("y", torch.full((n,), math.pi / 2, dtype=torch.float64)), CZRing()]
    return evolve(n, layers, torch.complex128)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_cz_ring_phases_on_plus_states(n):
    """CZ ring on |+>^n: amplitude 2^{-n/2} (-1)^(sum over ring edges of b_a b_b)."""
    psi = plus_state_through_ring(n)
    edges = [(q, q + 1) for q in range(n - 1)] + ([(n - 1, 0)] if n > 2 else [])
    bits = lambda b, q: (b >> (n - 1 - q)) & 1  # noqa: E731
    expected = torch.tensor(
        [(-1) ** sum(bits(b, u) * bits(b, v) for u, v in edges) for b in range(2**n)], dtype=torch.complex128
    ) / 2 ** (n / 2)
    torch.testing.assert_close(psi, expected, atol=1e-12, rtol=0)


def test_cz_ring_small_cases():
    # n = 2: exactly one CZ (CZ(0,1) CZ(1,0) would be the identity).
    torch.testing.assert_close(plus_state_through_ring(2), torch.tensor([1, 1, 1, -1], dtype=torch.complex128) / 2)
    # n = 1: nothing happens.
    torch.testing.assert_close(plus_state_through_ring(1), torch.tensor([1, 1], dtype=torch.complex128) / math.sqrt(2))
    # n = 3: edges (0,1), (1,2), (2,0); |111> picks up (-1)^3.
    psi = plus_state_through_ring(3) * math.sqrt(8)
    assert all(psi[b].real == pytest.approx(-1) for b in (0b111, 0b110, 0b101))
    assert psi[0b100].real == pytest.approx(1)
    # Observable check: the ring on |+>^3 is a stabiliser state with <Z_{q-1} X_q Z_{q+1}> = 1.
    obs = Observables(["Z2X0Z1", "X1Z0Z2", "X0"], 3)
    expected = torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(obs.expectations(plus_state_through_ring(3)), expected, atol=1e-12, rtol=0)


def test_empty_circuit_and_cz_on_zero_state():
    psi = evolve(3, [], torch.complex64)
    assert psi.shape == (8,) and psi[0] == 1 and psi.abs().sum() == 1
    psi = evolve(3, [CZRing(), Rotation("x", torch.zeros(3))], torch.complex64)
    torch.testing.assert_close(psi, evolve(3, [], torch.complex64))


def test_qubit_zero_is_most_significant():
    a = torch.tensor([math.pi, 0.0, 0.0], dtype=torch.float64)  # X on qubit 0 (up to phase)
    psi = evolve(3, [Rotation("x", a)], torch.complex128)
    assert abs(psi[0b100]) == pytest.approx(1)
    assert Observables(["Z0", "Z1"], 3).expectations(psi).tolist() == pytest.approx([-1.0, 1.0])


# --------------------------------------------------------------------------- observables


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_observables_equal_dense_matrices(n):
    gen = torch.Generator().manual_seed(n)
    labels = ["Z0", "X0", "Y0"] + ([f"X0X{n - 1}", f"Y0Z{n - 1}", f"Z{n - 1}Y0", "Y1Y0"] if n > 1 else [])
    if n >= 3:
        labels += ["Y0Z2", "X2Y1Z0", "Z0Z1Z2"]
    psi = random_state((2, 3), n, gen)
    e = Observables(labels, n).expectations(psi)
    assert e.shape == (2, 3, len(labels)) and not e.is_complex()
    for k, lab in enumerate(labels):
        P = dense_pauli(lab, n)
        ref = torch.einsum("...i,ij,...j->...", psi.conj(), P, psi).real
        torch.testing.assert_close(e[..., k], ref, atol=1e-12, rtol=0)


def test_diagonal_observables_in_single_precision():
    gen = torch.Generator().manual_seed(0)
    psi = random_state((4,), 4, gen)
    labels = ["Z0Z1", "Z2Z3", "Z1"]
    e32 = Observables(labels, 4).expectations(psi.to(torch.complex64))
    assert e32.dtype == torch.float32
    e64 = Observables(labels, 4).expectations(psi)
    torch.testing.assert_close(e32.double(), e64, atol=1e-6, rtol=0)


@pytest.mark.parametrize("bad", ["", "Z", "Z0Z0", "A1", "Z0 Z1", "z0"])
def test_parse_pauli_rejects_malformed(bad):
    with pytest.raises(ValueError):
        parse_pauli(bad)


def test_parse_pauli_rejects_qubit_out_of_range():
    with pytest.raises(ValueError, match="qubit 3"):
        parse_pauli("Z0X3", 3)
    assert parse_pauli("Y0Z2", 3).ops == (("Y", 0), ("Z", 2))
    with pytest.raises(ValueError):
        Observables([], 2)


# --------------------------------------------------------------------------- products, norm, precision


@pytest.mark.parametrize("n", [1, 3, 6, 9])
def test_apply_product_equals_kronecker_matrix(n):
    gen = torch.Generator().manual_seed(n)
    angles = torch.rand((2, n, 3), generator=gen, dtype=torch.float64) * 6
    mats = rotation_matrices("y", angles[..., 0], torch.complex128)
    mats = rotation_matrices("z", angles[..., 1], torch.complex128) @ mats
    mats = rotation_matrices("x", angles[..., 2], torch.complex128) @ mats
    psi = random_state((2,), n, gen)
    out = apply_product(psi, mats)
    for i in range(2):
        U = reduce(torch.kron, list(mats[i]))
        torch.testing.assert_close(out[i], U @ psi[i], atol=1e-12, rtol=0)


def random_layers(n: int, depth: int, shape, gen, dtype=torch.float64):
    layers = []
    for i in range(depth):
        for axis in "yzx":
            layers.append(Rotation(axis, torch.rand((*shape, n), generator=gen, dtype=dtype) * 2 * math.pi))
        if i % 2 == 0:
            layers.append(CZRing())
    return layers


@pytest.mark.parametrize("n", [1, 2, 4, 7, 10, 12])
def test_state_norm_stays_one(n):
    gen = torch.Generator().manual_seed(n)
    psi = evolve(n, random_layers(n, 6, (3, 2), gen, torch.float32), torch.complex64)
    assert psi.shape == (3, 2, 2**n) and psi.dtype == torch.complex64
    norm = psi.to(torch.complex128).norm(dim=-1)  # summed in double: only the state's own error counts
    torch.testing.assert_close(norm, torch.ones(3, 2, dtype=torch.float64), atol=1e-6, rtol=0)


def test_complex128_on_request_agrees_with_complex64():
    gen = torch.Generator().manual_seed(2)
    layers = random_layers(6, 5, (4,), gen)
    obs = Observables(["Z0Z1", "X0X1", "Y0Z2", "X5"], 6)
    e128 = expectations(6, layers, obs, torch.complex128)
    assert e128.dtype == torch.float64
    e64 = expectations(6, layers, obs, torch.complex64)
    assert e64.dtype == torch.float32
    torch.testing.assert_close(e64.double(), e128, atol=1e-5, rtol=0)
    norms = evolve(6, layers, torch.complex128).norm(dim=-1)
    torch.testing.assert_close(norms, torch.ones(4, dtype=torch.float64), atol=1e-12, rtol=0)


def test_broadcasting_agents_against_samples():
    """Per-agent angles (A, 1, n) and per-sample angles (A, B, n) broadcast to (A, B)."""
    gen = torch.Generator().manual_seed(4)
    shared = torch.rand((3, 1, 4), generator=gen, dtype=torch.float64)
    per = torch.rand((3, 5, 4), generator=gen, dtype=torch.float64)
    obs = Observables(["Z0", "X1Y2"], 4)
    layers = [Rotation("y", shared), CZRing(), Rotation("x", per), Rotation("z", shared)]
    e = expectations(4, layers, obs, torch.complex128)
    assert e.shape == (3, 5, 2)
    one = [Rotation("y", shared[1, 0]), CZRing(), Rotation("x", per[1, 3]), Rotation("z", shared[1, 0])]
    torch.testing.assert_close(e[1, 3], expectations(4, one, obs, torch.complex128), atol=1e-12, rtol=0)


# --------------------------------------------------------------------------- parameter shift


CASES = [
    dict(family="skolik_reuploading", n_qubits=3, n_layers=2, input_dim=3, observables=["Z0Z1", "X2", "Y0Z2"]),
    dict(family="skolik_baseline", n_qubits=2, n_layers=3, input_dim=2, observables=["Z0", "X0X1"]),
    dict(family="uqc_full", n_qubits=2, n_layers=3, input_dim=3, observables=["Z0", "Y1", "X0Z1"]),
    dict(family="uqc_partial", n_qubits=2, n_layers=2, input_dim=4, observables=["Z0Z1", "X1"], entanglement=False),
    dict(family="uqc_single", n_qubits=1, n_layers=4, input_dim=2, observables=["Z0", "X0", "Y0"]),
]


@pytest.mark.parametrize("cfg", CASES, ids=[c["family"] for c in CASES])
def test_parameter_shift_chained_to_parameters_equals_autograd(cfg):
    model = build_model({**cfg, "precision": "complex128"})
    gen = torch.Generator().manual_seed(9)
    A, B = 2, 3
    params = {
        k: (torch.rand((A, *s), generator=gen, dtype=torch.float64) * 4 - 2).requires_grad_(True)
        for k, s in model.shapes().items()
    }
    x = torch.rand((A, B, model.config.input_dim), generator=gen, dtype=torch.float64) * 2 - 1
    weights = torch.randn((A, B, model.config.n_actions), generator=gen, dtype=torch.float64)
    names = [k for k in params if k != "w_out"]

    layers = model.circuit(params, x)
    e = expectations(model.n, layers, model.observables, torch.complex128)
    auto = torch.autograd.grad((e * weights).sum(), [params[k] for k in names], retain_graph=True)

    shifts = parameter_shift(model.n, layers, model.observables, torch.complex128)
    outs, grad_outs = [], []
    for layer, g in zip(layers, shifts):
        if g is None:
            assert isinstance(layer, CZRing)
            continue
        # dL/d angle[..., q] = sum_k dE_k/d angle_q * weights_k, summed over broadcast (per-agent) dims.
        gl = (g * weights[..., None, :]).sum(-1).sum_to_size(layer.angles.shape)
        outs.append(layer.angles)
        grad_outs.append(gl)
    chained = torch.autograd.grad(outs, [params[k] for k in names], grad_outs)
    # ... and autograd through the model's own fast state path.
    fast = torch.autograd.grad((model.expectations(params, x) * weights).sum(), [params[k] for k in names])
    for k, ga, gs, gf in zip(names, auto, chained, fast):
        torch.testing.assert_close(gs, ga, atol=1e-10, rtol=0, msg=lambda m, k=k: f"{k}: {m}")
        torch.testing.assert_close(gf, gs, atol=1e-10, rtol=0, msg=lambda m, k=k: f"{k} (Model.expectations): {m}")


# --------------------------------------------------------------------------- samples-last helpers


def test_rz_phases_equal_rz_rotations_and_gradcheck():
    from study.numerics.simulator import rz_phases

    gen = torch.Generator().manual_seed(8)
    angles = torch.rand((2, 3, 4), generator=gen, dtype=torch.float64) * 6  # (A, n, B)
    D = rz_phases(angles, torch.complex128)  # (A, 2^n, B)
    plus = torch.full((2, 4, 3), math.pi / 2, dtype=torch.float64)  # |+++> then RZ per qubit, samples first
    psi = evolve(3, [Rotation("y", plus), Rotation("z", angles.transpose(1, 2))], torch.complex128)
    torch.testing.assert_close(D.transpose(1, 2) / math.sqrt(8), psi, atol=1e-12, rtol=0)
    a = angles[:1, :, :2].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: torch.view_as_real(rz_phases(t, torch.complex128)), (a,))


@pytest.mark.parametrize("n", [2, 5, 9])
@pytest.mark.parametrize("real", [True, False])
def test_apply_shared_equals_apply_product(n, real, monkeypatch):
    import study.numerics.simulator as sim

    gen = torch.Generator().manual_seed(n)
    a = torch.rand((2, n, 2), generator=gen, dtype=torch.float64) * 6
    mats = rotation_matrices("y", a[..., 0], torch.complex128)
    if not real:
        mats = rotation_matrices("z", a[..., 1], torch.complex128) @ mats
    shared = mats.real.contiguous() if real else mats
    psi = random_state((2, 3), n, gen)  # (A, B, 2^n)
    ref = apply_product(psi, mats[:, None])
    for dense_max, block in [(9, 4), (0, 4), (0, 2)]:
        monkeypatch.setattr(sim, "DENSE_MAX", dense_max)
        monkeypatch.setattr(sim, "AGENT_BLOCK", block)
        out = sim.apply_shared(psi.transpose(1, 2).contiguous(), shared)
        torch.testing.assert_close(out.transpose(1, 2), ref, atol=1e-12, rtol=0)


def _chain_reference(x0, angles, phase0, mats, ring):
    """phase_chain with dense matrices: x <- kron(mats_l) (D_l * x), D_l = exp(-i/2 sum_q a_q Z_q) (CZ ring)."""
    import study.numerics.simulator as sim

    n = angles.shape[-2]
    z = sim.constant("z", n, torch.float64, "cpu")
    x = x0.to(torch.complex128)
    for layer in range(angles.shape[1]):
        theta = -0.5 * z @ angles[:, layer] + (phase0[:, None] if layer == 0 else 0)
        d = torch.polar(torch.ones_like(theta), theta)
        if ring:
            d = d * sim.cz_ring_signs(n, torch.float64, "cpu")[:, None]
        x = sim.kron_matrices(mats[:, layer]).to(torch.complex128) @ (d * x)
    return x


@pytest.mark.parametrize("n,ring,x0_real", [(3, True, True), (6, True, False), (7, False, True), (7, True, True)])
def test_phase_chain_equals_dense_layers_in_slices(n, ring, x0_real, monkeypatch):
    """The hand-differentiated chain (half-register factors, CZ signs across the halves, agent slices, conj
    backward) equals dense matrices, values and gradients."""
    import study.numerics.simulator as sim

    monkeypatch.setattr(sim, "CHAIN_BYTES", 1)  # one agent per slice
    monkeypatch.setattr(sim, "AGENT_BLOCK", 3)
    gen = torch.Generator().manual_seed(n)
    A, L, B = 3, 3, 4
    x0 = torch.randn((A, 2**n, 1), generator=gen, dtype=torch.float64)
    x0 = x0 if x0_real else x0 * torch.randn((A, 2**n, B), generator=gen, dtype=torch.complex128)
    angles = torch.rand((A, L, n, B), generator=gen, dtype=torch.float64) * 6
    phase0 = torch.rand((A, B), generator=gen, dtype=torch.float64) * 6
    mats = rotation_matrices("y", torch.rand((A, L, n), generator=gen, dtype=torch.float64) * 6, torch.complex128)
    inputs = [t.requires_grad_(True) for t in (x0, angles, phase0, mats.real.contiguous())]
    out, ref = sim.phase_chain(*inputs, ring), _chain_reference(*inputs, ring)
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    w = torch.randn(out.shape, generator=gen, dtype=torch.complex128)
    grads = [torch.autograd.grad((psi * w).real.sum(), inputs) for psi in (out, ref)]
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
