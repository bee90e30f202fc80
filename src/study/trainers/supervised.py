"""Supervised make_classification study (docs/study.md#s8, paper Fig. 10-11 / Table 7; claim 10 of S9).

For every n in ``qubits`` and every family (Skolik re-uploading, full-encoding
UQC; n qubits, L = 5, paper initialisation of S1.5) ``models`` independently
initialised models are trained together, as a stack of agents, with
study.numerics.optim.StackedAMSGrad and the learning rates of S2.

Choices the paper leaves open (written down here, and in the notebook):

- Data: ``sklearn.datasets.make_classification(n_samples, n_features=n,
  n_informative=2, n_redundant=min(2, n - 2), n_repeated=0, n_classes=2)``,
  i.e. sklearn's defaults wherever they are valid (n >= 4) and no redundant
  feature at n = 2, where the defaults do not fit (two clusters per class need
  two informative features). ``informative="all"`` makes every feature
  informative instead (n_informative = n, no redundant feature), a harder
  problem for checking how much the verdicts depend on this choice. The
  random_state is derived from ``seed`` (or ``data_seed``, to draw another
  dataset with the same models) and n, so both families see the same data at
  each n.
- Split: seeded, stratified ``train_test_split`` with ``validation_fraction``
  (0.2: 400 training, 100 validation points).
- Features: standardised with the training set's mean and standard deviation.
  UQC sees them as they are (as it sees raw CartPole observations); Skolik sees
  them through its own encoding atan(lambda x) (S1.2), without the extra
  arctan applied to CartPole observations, which would squeeze the angles
  into (-0.91, 0.91).
- Outputs: two "Q-values" w_out[a] (<O_a> + 1) / 2 (``skolik`` rescaling, range
  [0, w_out] like the one-hot target), O = the two half Z products of the qubit
  scaling study; w_out trainable, initialised to 1.
- Loss: MSE over the batch and both outputs against the one-hot label;
  predicted class = argmax of the two outputs.
- Batches: each model shuffles the training set with its own seed every epoch
  (``batches: per_model``, the default, as independent trainings of one model
  each would); ``batches: shared`` gives every model of one n, of both
  families, the same shuffle, so that the spread over models is the
  initialisation's alone. Batches of ``batch_size``, the last one smaller
  (400 = 12 x 32 + 16).
- Per epoch and model: ``train_acc`` and ``val_acc`` (whole sets, after the
  epoch), ``mse`` (mean training-batch loss during the epoch), ``val_mse``,
  ``grad_norm`` (norm over all parameters, mean over the epoch's batches).
  ``grad_norm_var`` is the variance over models of each step's norm (as S5
  does per training step), averaged over the epoch's steps.
  ``grad_norm_body`` and ``grad_norm_body_var`` are the same without the
  output weight w_out: with per-model batches w_out's gradient carries each
  batch's class imbalance, which does not depend on n.
- The paper gives no number of epochs; ``epochs`` defaults to 50.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Literal

import numpy as np
import torch

from ..base import calibrate
from ..base.config import derive_seed, field, from_dict, require, require_device, require_even_qubits
from ..base.errors import DivergedError
from ..numerics.circuits import fast, half_z_observables
from ..numerics.gradients import grad_norms
from ..numerics.models import Model, ModelConfig
from ..numerics.optim import LearningRates, StackedAMSGrad, param_learning_rates
from ..records import checkpoint
from ..records.devices import available_device
from ..records.kinds import Metrics, Progress, RunKind
from ..records.preflight import complex_bytes, graph_states

SupervisedFamily = Literal["skolik_reuploading", "uqc_full"]
FAMILIES = ("skolik_reuploading", "uqc_full")
METRICS = ("train_acc", "val_acc", "mse", "val_mse", "grad_norm", "grad_norm_body")  # per (n, epoch, model)
PER_EPOCH = ("grad_norm_var", "grad_norm_body_var")  # per (n, epoch): variances over models
EVAL_CHUNK = 32  # samples per no-grad evaluation call (bounds memory; fastest of 8-128 at 12 qubits)


@dataclass(frozen=True)
class SupervisedConfig:
    """The Fig. 10-11 study: both families at every n (docs/study.md#s8)."""

    qubits: tuple[int, ...] = field((2, 4, 6, 8, 10, 12), "numbers of qubits n = features (even, >= 2)")
    models: int = field(10, "independently initialised models per (family, n)")
    epochs: int = field(50, "training epochs (the paper does not say)")
    batch_size: int = field(32, "minibatch size")
    n_samples: int = field(500, "make_classification points")
    validation_fraction: float = field(0.2, "share of the points held out (stratified, seeded)")
    families: tuple[SupervisedFamily, ...] = field(FAMILIES, "skolik_reuploading and/or uqc_full")
    informative: Literal["two", "all"] = field(
        "two", "make_classification: 2 informative features (sklearn default) or all n")
    batches: Literal["per_model", "shared"] = field(
        "per_model", "per_model: each model shuffles with its own seed; shared: every model of one n the same")
    n_layers: int = field(5, "layers L")
    lr: LearningRates = field(LearningRates(), "AMSGrad learning rate per parameter group (docs/study.md#s2)")
    seed: int = field(0, "master seed: initialisation and shuffles derive from it, and the data unless data_seed")
    data_seed: int | None = field(None, "seed of make_classification and the split (None: the master seed)")
    precision: Literal["complex64", "complex128"] = field("complex64", "state-vector precision")
    device: str = field("cpu", "torch device, e.g. cpu or cuda; auto in a sweep picks the faster per run")
    arithmetic: Literal["exact", "fast"] = fast.arithmetic_field()

    def __post_init__(self):
        require_even_qubits("qubits", self.qubits, "two half-product observables")
        require(self.models >= 1, "models", self.models, "must be >= 1")
        require(self.epochs >= 1, "epochs", self.epochs, "must be >= 1")
        require(self.batch_size >= 1, "batch_size", self.batch_size, "must be >= 1")
        require(0 < self.validation_fraction < 1, "validation_fraction", self.validation_fraction,
                "must lie strictly between 0 and 1")
        n_val = round(self.n_samples * self.validation_fraction)
        require(self.n_samples >= 8 and 2 <= n_val <= self.n_samples - 2, "n_samples", self.n_samples,
                "needs at least 2 training and 2 validation points of each split (>= 8 points)")
        require(len(self.families) >= 1 and all(f in FAMILIES for f in self.families), "families",
                self.families, f"choose from {', '.join(FAMILIES)}")
        require(len(set(self.families)) == len(self.families), "families", self.families, "lists a family twice")
        require(self.informative in ("two", "all"), "informative", self.informative, "must be 'two' or 'all'")
        require(self.batches in ("per_model", "shared"), "batches", self.batches, "must be 'per_model' or 'shared'")
        require(self.n_layers >= 1, "n_layers", self.n_layers, "must be >= 1")
        require(self.precision in ("complex64", "complex128"), "precision", self.precision,
                "must be 'complex64' or 'complex128'")
        require_device("device", self.device)
        fast.require_arithmetic("arithmetic", self.arithmetic)



def _as_config(config: SupervisedConfig | dict) -> SupervisedConfig:
    return from_dict(SupervisedConfig, config) if isinstance(config, dict) else config


# --------------------------------------------------------------------------- data and models


@dataclass(frozen=True)
class Dataset:
    """Standardised train/validation features (N, n) and binary labels (N,)."""

    x_train: np.ndarray
    y_train: np.ndarray
    x_val: np.ndarray
    y_val: np.ndarray


def make_dataset(
    n: int, n_samples: int = 500, validation_fraction: float = 0.2, seed: int = 0, informative: str = "two"
) -> Dataset:
    """make_classification with n features, a stratified seeded split, training-set standardisation."""
    from sklearn.datasets import make_classification  # 2.6 s with the line below: only this kind's runs
    from sklearn.model_selection import train_test_split  # as above

    n_inf, n_red = (2, min(2, n - 2)) if informative == "two" else (n, 0)
    x, y = make_classification(
        n_samples=n_samples, n_features=n, n_informative=n_inf, n_redundant=n_red, n_repeated=0,
        n_classes=2, random_state=derive_seed(seed, 0, n),
    )
    x_tr, x_va, y_tr, y_va = train_test_split(
        x, y, test_size=validation_fraction, stratify=y, random_state=derive_seed(seed, 1, n) % 2**31
    )
    mean, std = x_tr.mean(0), x_tr.std(0)
    std = np.where(std > 0, std, 1.0)
    return Dataset((x_tr - mean) / std, y_tr.astype(np.int64), (x_va - mean) / std, y_va.astype(np.int64))


def model_config(config: SupervisedConfig, family: str, n: int) -> ModelConfig:
    """n qubits, n features, both scalings trainable, paper initialisation, skolik rescaling."""
    return ModelConfig(
        family=family, n_qubits=n, n_layers=config.n_layers, input_dim=n, observables=half_z_observables(n),
        entanglement=True, input_scaling=True, output_scaling=True, rescaling="skolik", init="paper",
        precision=config.precision,
    )


def mse(q: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Per-model MSE (A,) of outputs q (A, B, 2) against one-hot labels (A, B)."""
    onehot = torch.nn.functional.one_hot(labels, q.shape[-1]).to(q.dtype)
    return ((q - onehot) ** 2).mean(dim=(-2, -1))


@torch.no_grad()
def evaluate(
    model: Model, params: dict[str, torch.Tensor], x: torch.Tensor, y: torch.Tensor
) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy and MSE (A,) of every model on the whole set x (N, d), y (N,), in chunks."""
    A = next(iter(params.values())).shape[0]
    correct = torch.zeros(A, dtype=torch.float64, device=x.device)
    sq = torch.zeros(A, dtype=torch.float64, device=x.device)
    for i in range(0, len(x), EVAL_CHUNK):
        xb, yb = x[i : i + EVAL_CHUNK], y[i : i + EVAL_CHUNK]
        q = model(params, xb[None].expand(A, *xb.shape))
        correct += (q.argmax(-1) == yb[None]).double().sum(-1)
        sq += mse(q, yb[None].expand(A, len(yb))).double() * len(yb)
    return (correct / len(x)).cpu().numpy(), (sq / len(x)).cpu().numpy()


def train(
    config: SupervisedConfig, family: str, n: int, data: Dataset, progress=None
) -> dict[str, np.ndarray]:
    """Train the stack of ``models`` models of one (family, n); per-epoch metrics (epochs, models)."""
    device = available_device(config.device)
    model = Model(model_config(config, family, n), arithmetic=config.arithmetic)
    fam = FAMILIES.index(family)
    A, E = config.models, config.epochs
    params = model.init_params([derive_seed(config.seed, 2, fam, n, k) for k in range(A)], device)
    lrs = param_learning_rates(model, config.lr)
    opt = StackedAMSGrad(params, lrs)
    mask = torch.ones(A, dtype=torch.bool, device=device)
    x_tr = torch.as_tensor(data.x_train, dtype=model.dtype, device=device)
    y_tr = torch.as_tensor(data.y_train, device=device)
    x_va = torch.as_tensor(data.x_val, dtype=model.dtype, device=device)
    y_va = torch.as_tensor(data.y_val, device=device)
    shared = config.batches == "shared"  # one shuffle for every model of this n, of either family
    seeds = [derive_seed(config.seed, 3, n)] if shared else [derive_seed(config.seed, 3, fam, n, k) for k in range(A)]
    shufflers = [torch.Generator().manual_seed(s) for s in seeds]
    N = len(x_tr)
    out = {k: np.zeros((E, A)) for k in METRICS}
    out.update({k: np.zeros(E) for k in PER_EPOCH})
    for epoch in range(E):
        perm = torch.stack([torch.randperm(N, generator=g) for g in shufflers]).expand(A, N).to(device)  # (A, N)
        losses, norms, bodies = [], [], []
        for i in range(0, N, config.batch_size):
            idx = perm[:, i : i + config.batch_size]  # (A, B): each model's own batch
            leaves = {k: v.detach().requires_grad_(True) for k, v in params.items()}
            loss = mse(model(leaves, x_tr[idx]), y_tr[idx])
            grads = dict(zip(leaves, torch.autograd.grad(loss.sum(), list(leaves.values()))))
            opt.step(params, grads, mask)
            losses.append(loss.detach().double().cpu().numpy())
            g = {k: v.double() for k, v in grad_norms(model, grads).items()}
            norms.append(g["total"].cpu().numpy())
            bodies.append((g["total"] ** 2 - g["output_scaling"] ** 2).clamp(min=0).sqrt().cpu().numpy())
            if not (np.isfinite(losses[-1]).all() and np.isfinite(norms[-1]).all()):  # stop, never store NaN
                step = epoch * -(-N // config.batch_size) + i // config.batch_size + 1
                raise DivergedError(
                    step, f"{family} n={n}: loss {losses[-1].max():.3g}, gradient norm {norms[-1].max():.3g}")
        out["mse"][epoch] = np.mean(losses, axis=0)
        for key, series in (("grad_norm", norms), ("grad_norm_body", bodies)):
            arr = np.array(series)  # (steps, A)
            out[key][epoch] = arr.mean(0)
            out[f"{key}_var"][epoch] = arr.var(1, ddof=1).mean() if A > 1 else np.nan
        out["train_acc"][epoch], _ = evaluate(model, params, x_tr, y_tr)
        out["val_acc"][epoch], out["val_mse"][epoch] = evaluate(model, params, x_va, y_va)
        if progress is not None:
            progress(epoch)
    return out


# --------------------------------------------------------------------------- run kind


def check_state(config: SupervisedConfig | dict, state) -> None:
    """Raise ValueError unless a saved (metrics, items done) fits this run: its qubits, families and shapes."""
    config = _as_config(config)
    Q, E, A = len(config.qubits), config.epochs, config.models
    checkpoint.check_item_state(state, config.qubits, {(f, n) for f in config.families for n in config.qubits},
                                lambda key: (Q, E) if key.endswith(PER_EPOCH) else (Q, E, A))


def execute(config: SupervisedConfig | dict, progress: Progress | None = None) -> Metrics:
    """Every (family, n): keys ``<family>.<metric>`` of shape (len(qubits), epochs, models) and
    ``<family>.grad_norm_var`` and ``<family>.grad_norm_body_var`` (len(qubits), epochs); plus ``qubits``."""
    config = _as_config(config)
    Q, E, A = len(config.qubits), config.epochs, config.models
    ck = checkpoint.current()  # a killed run resumes after its last saved (family, n), if it fits this run
    fits = partial(check_state, config)
    out, finished = (ck and ck.load_state(fits)) or ({"qubits": np.array(config.qubits, dtype=np.int64)}, set())
    total = len(config.families) * Q * E
    done = len(finished) * E
    for i, n in enumerate(config.qubits):
        data_seed = config.seed if config.data_seed is None else config.data_seed
        data = make_dataset(n, config.n_samples, config.validation_fraction, data_seed, config.informative)
        for family in (f for f in config.families if (f, n) not in finished):
            def tick(epoch, family=family, n=n):
                nonlocal done
                done += 1
                if progress is not None:
                    progress(done, total, family=family, n=n, epoch=epoch + 1)

            res = train(config, family, n, data, tick)
            for key, value in res.items():
                shape = (Q, E) if key in PER_EPOCH else (Q, E, A)
                out.setdefault(f"{family}.{key}", np.full(shape, np.nan))[i] = value
            finished.add((family, n))
            if ck is not None:
                ck.tick_state((out, finished))
    return out


def _steps_per_epoch(config: SupervisedConfig) -> tuple[int, int]:
    n_val = round(config.n_samples * config.validation_fraction)
    n_train = config.n_samples - n_val
    return -(-n_train // config.batch_size), n_train


def work(config: SupervisedConfig | dict) -> dict:
    """Size of a run: models, epochs, optimiser steps and circuit evaluations."""
    config = _as_config(config)
    steps, n_train = _steps_per_epoch(config)
    runs = len(config.families) * len(config.qubits)
    per_epoch = config.models * (n_train + config.n_samples)  # training forwards + whole-set evaluation
    return {
        "runs": 1,
        "agents": runs * config.models,  # models trained, over all (family, n)
        "epochs": config.epochs,
        "steps": runs * config.epochs * steps,
        "circuits": runs * config.epochs * per_epoch,
    }


@lru_cache(maxsize=None)
def _calibrate(family: str, models: int, batch_size: int, n_samples: int, val: float, precision: str, device: str,
               arithmetic: str = "exact"):
    """Seconds of one epoch a + b 2^n for one family, from timed epochs at n = 6 and n = 10 (cached)."""
    times = {}
    for n in (6, 10):
        cfg = SupervisedConfig(qubits=(n,), models=models, epochs=1, batch_size=batch_size, n_samples=n_samples,
                               validation_fraction=val, families=(family,), precision=precision, device=device,
                               arithmetic=arithmetic)
        data = make_dataset(n, n_samples, val, 0)
        times[n] = calibrate.time_call(partial(train, cfg, family, n, data), repeats=1, warmup=0).best
    b = max((times[10] - times[6]) / (2**10 - 2**6), 0.0)
    return max(times[6] - b * 2**6, 0.0), b


def estimate_seconds(config: SupervisedConfig | dict) -> float:
    """Predicted wall time: per family an epoch costs a + b 2^n, from a short cached calibration."""
    config = _as_config(config)
    total = 0.0
    for family in config.families:
        a, b = _calibrate(family, config.models, config.batch_size, config.n_samples, config.validation_fraction,
                          config.precision, config.device, config.arithmetic)
        total += sum(config.epochs * (a + b * 2**n) for n in config.qubits)
    return calibrate.Estimate(total)

def memory_bytes(config: SupervisedConfig) -> dict[str, float]:
    """Bytes of the state vectors (with their autograd graph) of the largest n, and of the data."""
    dim, c = 2 ** max(config.qubits), complex_bytes(config.precision)  # integers: no overflow at many qubits
    train = config.models * config.batch_size * graph_states(config.n_layers) * dim * c
    evaluate = config.models * 32 * 2 * dim * c  # no-grad evaluation in chunks of 32 samples
    return {"state vectors": max(train, evaluate), "data": config.n_samples * max(config.qubits) * 8}


class SupervisedKind(RunKind):
    """Run kind ``supervised``: the functions of this module."""

    config, execute, work = SupervisedConfig, staticmethod(execute), staticmethod(work)
    estimate_seconds, memory_bytes = staticmethod(estimate_seconds), staticmethod(memory_bytes)


KIND = SupervisedKind()
