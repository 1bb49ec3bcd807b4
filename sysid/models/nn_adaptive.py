"""``nn-adaptive``: a shared representation of the aerodynamic residual with a linear head per
condition, after Neural-Fly's DAIML (O'Connell et al., Science Robotics 2022).

The derivative is the grey-box physics (as in `sysid.models.hybrid`) plus a residual of the
six accelerations ``d_vx .. d_wz``::

    r(s, u) = [phi(x), 1] A                x = [v, w, sin(euler), cos(euler), u...] standardised

``phi`` (a ReLU net with ``n_basis`` outputs) is shared by every condition; the head ``A``
(``(n_basis + 1, 6)``, standardised residual units) belongs to one condition. A flight's
condition is its ``condition`` tag (`sysid.dataset_meta.DatasetMeta.condition`), else the
flight itself.

Training (DAIML): at each step, for every training condition, a random half of a minibatch
fits that condition's head by ridge least squares (differentiable, `torch.linalg.solve`) and
the other half scores it; the loss, averaged over conditions, trains ``phi``. With
``adversarial > 0``, DAIML's adversarial term is added: a critic learns to tell the conditions
apart from ``phi`` and ``phi`` is trained against it (off by default). Early stopping adapts
on the first half (in time) of each validation flight and scores the second. After training,
one head per condition and a pooled head (every training row; the head used before any
adaptation) are fitted by ridge least squares.

Adaptation (from data before a time only):

- `NNAdaptive.adapt`: the head of a new flight from its samples with ``t < until_s``, as the
  posterior mean of a Gaussian prior around the pooled head (ridge least squares on the
  ``d_*`` targets);
- `NNAdaptive.predict_online`: a Kalman filter per linear acceleration with a random-walk head,
  measured at sample ``k`` by the forward difference ``(v[k+1] - v[k]) / dt`` against the
  physics, so that the prediction at sample ``n`` uses only samples ``< n`` (the angular
  accelerations keep the window's head).

The model reports no wind (a head is not a wind); rollouts and SCP use the window-adapted
head, Jacobians come from torch autograd through ``phi`` (batched, `NetworkModel`) plus the
grey-box's analytic ones; SCP's smoothed Jacobians (`NetworkModel.smoothed_jacobians`) are those
of ``phi`` with each ReLU a softplus, as for the other networks.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from typing import Any, Self

import numpy as np
import torch

from sysid.dataset import FlightDataset
from sysid.errors import FitError
from sysid.input_lag import apply_input_lag
from sysid.models.adaptive import OnlinePrediction
from sysid.models.base import (
    DYNAMIC_INDEX,
    InputSpec,
    check_sample_count,
    dataset_hash,
    flight_arrays,
    model_inputs,
    resolve_inputs,
    split_flights,
)
from sysid.models.capabilities import OnlinePredictor
from sysid.models.hybrid import HybridModel
from sysid.models.nn import smoothed_forward
from sysid.models.training import (
    EarlyStopping,
    GroupMLP,
    TrainConfig,
    TrainingCurve,
    seeded,
)

_STD_FLOOR = 1e-8


class NNAdaptive(HybridModel, OnlinePredictor):
    """Grey-box physics plus a shared residual basis ``phi`` with a linear head per condition.

    Parameters
    ----------
    greybox
        Keyword arguments of the `GreyBox` physics (None: its defaults, as for the hybrid; a
        windy training flight's offset goes to its condition's head).
    hidden
        Hidden layer sizes of ``phi`` (default ``(32, 32)``).
    n_basis
        Outputs of ``phi``; the head has one more row, a constant.
    ridge
        Ridge weight of every head fit (prior precision around the pooled head, standardised).
    head_walk
        Random-walk intensity of the online head (standardised units per sqrt(s)).
    adversarial
        Weight of DAIML's adversarial term (a critic that tells the training conditions apart
        from ``phi``); 0, the default, leaves it out.
    max_epochs, batch_size, learning_rate, weight_decay, patience, val_fraction, seed,
    skip_saturated, use_vbat, n_threads
        As for `sysid.models.nn.BansalNN`; ``batch_size`` is the minibatch of each condition.
    """

    name = "nn-adaptive"
    hidden_default = (32, 32)

    def __init__(
        self,
        greybox: Mapping[str, Any] | None = None,
        hidden: Sequence[int] | None = None,
        n_basis: int = 8,
        ridge: float = 0.1,
        head_walk: float = 0.5,
        adversarial: float = 0.0,
        max_epochs: int = 300,
        batch_size: int | None = 256,
        learning_rate: float = 1e-3,
        weight_decay: float = 0.0,
        patience: int = 30,
        val_fraction: float = 0.2,
        seed: int = 0,
        skip_saturated: bool = True,
        use_vbat: bool | None = None,
        n_threads: int | None = None,
    ) -> None:
        super().__init__(
            greybox=greybox,
            hidden=hidden,
            max_epochs=max_epochs,
            batch_size=batch_size,
            learning_rate=learning_rate,
            weight_decay=weight_decay,
            patience=patience,
            val_fraction=val_fraction,
            seed=seed,
            skip_saturated=skip_saturated,
            use_vbat=use_vbat,
            n_threads=n_threads,
        )
        self.n_basis = n_basis
        self.ridge = ridge
        self.head_walk = head_walk
        self.adversarial = adversarial

    def groups(self, spec: InputSpec) -> list[tuple[list[int], int, list[int]]]:
        return [(list(range(12 + len(spec.columns))), int(self.n_basis), self._hidden())]

    # -- fitting ------------------------------------------------------------------------
    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Fit the physics, then ``phi`` across the training conditions, then the heads.

        Parameters
        ----------
        train
            Training flights, with derivative targets (``d_<state>`` columns) and one control
            kind; flights sharing a ``condition`` tag share a head.
        val
            Validation flights for early stopping (none: held out from `train`).

        Raises
        ------
        FitError
            Control kind ``none`` or mixed kinds, too few samples, or non-finite data.
        """
        started = time.perf_counter()
        spec = resolve_inputs(
            train, val, family=self.name, kinds=self.kinds, use_vbat=self.use_vbat
        )
        cols = spec.columns
        flights = flight_arrays(train, cols, family=self.name, skip_saturated=self.skip_saturated)
        condition_of = {ds.name: ds.meta.condition for ds in train}
        if val:
            val_flights = flight_arrays(
                val, cols, family=self.name, skip_saturated=self.skip_saturated
            )
        else:
            flights, val_flights = split_flights(flights, self.val_fraction, self.seed)
        self.control_kind_ = spec.control_kind
        self.input_columns_ = cols
        self.control_normalisation_ = spec.normalisation
        self._prepare(train, val, spec)
        zeros = torch.zeros(1, 12, dtype=torch.float64), torch.zeros(1, len(cols)).double()
        self.n_features_ = int(self.features(*zeros).shape[-1])
        groups = self.groups(spec)
        by_condition: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        for f in flights:
            key = condition_of.get(f.name.split("[")[0], f.name)
            by_condition.setdefault(key, []).append(self._arrays([f]))
        sets = {
            k: tuple(np.concatenate(p) for p in zip(*v, strict=True))
            for k, v in by_condition.items()
        }
        x_all = np.concatenate([x for x, _ in sets.values()])
        y_all = np.concatenate([y for _, y in sets.values()])
        n_params = sum(p.numel() for p in GroupMLP(self.n_features_, groups).parameters())
        check_sample_count(self.name, len(x_all), n_params // 10, 6)
        x_mean, x_std = x_all.mean(axis=0), x_all.std(axis=0)
        y_mean, y_std = y_all.mean(axis=0), y_all.std(axis=0)
        self.normalisation_ = {
            "feature_mean": x_mean,
            "feature_std": np.where(x_std > _STD_FLOOR, x_std, 1.0),
            "target_mean": y_mean,
            "target_std": np.where(y_std > _STD_FLOOR, y_std, 1.0),
        }
        norm = self.normalisation_

        def standard(x: np.ndarray, y: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
            xs = (x - norm["feature_mean"]) / norm["feature_std"]
            ys = (y - norm["target_mean"]) / norm["target_std"]
            return torch.as_tensor(xs, dtype=torch.float32), torch.as_tensor(
                ys, dtype=torch.float32
            )

        train_sets = [standard(x, y) for x, y in sets.values()]
        val_sets = [standard(*self._arrays([f])) for f in val_flights]
        val_sets = [v for v in val_sets if len(v[0]) >= 8]
        net, curve = self._train(groups, train_sets, val_sets)
        self._set_net(net)
        self.training_curve_ = curve.to_dict()
        with torch.no_grad():
            basis = [self._basis_np(x.double()) for x, _ in train_sets]
        targets = [y.double().numpy() for _, y in train_sets]
        self.condition_names_ = list(sets)
        self.condition_heads_ = np.stack(
            [_ridge(b, y, self.ridge) for b, y in zip(basis, targets, strict=True)]
        )
        self.pooled_head_ = _ridge(np.concatenate(basis), np.concatenate(targets), self.ridge)
        self.head_ = self.pooled_head_.copy()
        self.head_cov_ = None
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _train(
        self,
        groups: list[tuple[list[int], int, list[int]]],
        train_sets: list[tuple[torch.Tensor, torch.Tensor]],
        val_sets: list[tuple[torch.Tensor, torch.Tensor]],
    ) -> tuple[GroupMLP, TrainingCurve]:
        """DAIML's inner loop: per condition, fit a head on half a batch, score the other;
        with `adversarial`, minus that weight times the loss of a critic that tells the
        conditions apart from ``phi`` (so that ``phi`` leaves the condition to the head)."""
        curve = TrainingCurve()
        with seeded(self.seed, self.n_threads):
            net = GroupMLP(self.n_features_, groups).float()
            optimiser = torch.optim.Adam(
                net.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay
            )
            generator = torch.Generator().manual_seed(self.seed)
            critic = None
            if self.adversarial > 0 and len(train_sets) > 1:
                critic = _Critic(int(self.n_basis), len(train_sets), self.learning_rate)
            longest = max(len(x) for x, _ in train_sets)
            batch = longest if self.batch_size is None else min(int(self.batch_size), longest)
            steps = max(1, -(-longest // batch))
            stopping = EarlyStopping(
                net,
                curve,
                max_epochs=self.max_epochs,
                patience=self.patience,
                min_improvement=TrainConfig.min_improvement,  # the other networks' default
            )
            for epoch in range(1, self.max_epochs + 1):
                net.train()
                total = 0.0
                for _ in range(steps):
                    optimiser.zero_grad(set_to_none=True)
                    loss = torch.zeros(())
                    bases, labels = [], []
                    for c, (x, y) in enumerate(train_sets):
                        idx = torch.randperm(len(x), generator=generator)[: max(batch, 8)]
                        half = len(idx) // 2
                        fit_i, score_i = idx[:half], idx[half:]
                        head = _ridge_torch(_with_one(net(x[fit_i])), y[fit_i], self.ridge)
                        phi = net(x[score_i])
                        loss = loss + torch.mean((_with_one(phi) @ head - y[score_i]) ** 2)
                        bases.append(phi)
                        labels.append(torch.full((len(phi),), c, dtype=torch.long))
                    loss = loss / len(train_sets)
                    if critic is not None:
                        loss = loss - self.adversarial * critic.step(bases, labels)
                    loss.backward()
                    optimiser.step()
                    total += float(loss.detach())
                net.eval()
                train_loss = total / steps
                val_loss = _sequential_loss(net, val_sets, self.ridge) if val_sets else train_loss
                if stopping.should_stop(epoch, train_loss, val_loss):
                    break
            stopping.restore()
        return net, curve

    # -- evaluation ---------------------------------------------------------------------
    def _basis_np(self, x_standard: torch.Tensor) -> np.ndarray:
        """``[phi, 1]`` ``(n, n_basis + 1)`` of standardised features (float64 net)."""
        with torch.no_grad():
            return _with_one(self.net_(x_standard.double())).numpy()

    @property
    def head_(self) -> np.ndarray:
        """The current head ``(n_basis + 1, 6)`` (standardised): pooled, or adapted."""
        return self._head

    @head_.setter
    def head_(self, value: np.ndarray) -> None:
        self._head = np.asarray(value, dtype=float)
        self._head_t = torch.as_tensor(self._head, dtype=torch.float64)

    def _net_dynamics(
        self, s: torch.Tensor, u: torch.Tensor, net: torch.nn.Module | None = None
    ) -> torch.Tensor:
        st = self._stats
        x = (self.features(s, u) - st["feature_mean"]) / st["feature_std"]
        net = self.net_ if net is None else net
        # SCP's staged linearisation sets a sharpness (`NetworkModel.smoothed_jacobians`).
        sharpness = getattr(self, "_sharpness", None)
        phi = net(x) if sharpness is None else smoothed_forward(net, x, sharpness)
        return (_with_one(phi) @ self._head_t) * st["target_std"] + st["target_mean"]

    def _standard_rows(
        self, s: np.ndarray, u: np.ndarray, accel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Basis ``(n, n_basis + 1)`` and standardised residual targets ``(n, 6)``."""
        st = self.normalisation_
        x = (self._features_np(np.array(s), np.array(u)) - st["feature_mean"]) / st["feature_std"]
        base = self._base_derivative(s, u)[:, list(DYNAMIC_INDEX)]
        y = (accel - base - st["target_mean"]) / st["target_std"]
        return self._basis_np(torch.as_tensor(x)), y

    # -- adaptation ---------------------------------------------------------------------
    def adapt(self, data: FlightDataset, *, until_s: float) -> Self:
        """Fit this flight's head from its samples with ``t < until_s`` (never after).

        Ridge least squares around the pooled head on the ``d_*`` residuals; sets `head_` and
        ``head_cov_`` (the posterior covariance of each head column, in units of the
        residual variance). Returns the model.

        Parameters
        ----------
        data
            One flight with ``d_*`` targets and the model's input columns.
        until_s
            Time (s, the flight's clock): samples at or after it are not read.

        Raises
        ------
        FitError
            Fewer than 20 usable samples before `until_s`.
        """
        self.check_fitted()
        frame = data.frame
        early = FlightDataset(
            frame.loc[frame["t"].to_numpy() < until_s].reset_index(drop=True), data.meta
        )
        if early.n_samples < 20:
            raise FitError(
                f"{self.name}: {data.name} has {early.n_samples} sample(s) before t = "
                f"{until_s:g} s; adapt on a longer window (--adapt-s)"
            )
        (f,) = flight_arrays(
            [early], self.input_columns_, family=self.name, skip_saturated=self.skip_saturated
        )
        u = apply_input_lag(f.inputs, f.dt_s, self.input_lag_s_)
        k = f.keep
        basis, y = self._standard_rows(f.states[k], u[k], f.targets[k][:, list(DYNAMIC_INDEX)])
        gram = basis.T @ basis + self.ridge * np.eye(basis.shape[1])
        self.head_ = self.pooled_head_ + np.linalg.solve(
            gram, basis.T @ (y - basis @ self.pooled_head_)
        )
        self.head_cov_ = np.linalg.inv(gram)
        return self

    def predict_online(self, data: FlightDataset, *, from_s: float) -> OnlinePrediction:
        """One-step predictions with the head tracked by a Kalman filter from `from_s` on.

        Rows before `from_s` use the current head (`adapt` first); from there the head column
        of each linear acceleration is a random walk of intensity `head_walk`, measured at
        sample ``k`` by the forward difference of ``v`` against the physics, so that the
        prediction at sample ``n`` has seen only samples ``< n``. The noise of each output is
        the variance of that measurement's residual before `from_s`. The angular
        accelerations keep the current head (a forward difference of the body rates is too
        noisy to track them). The model's own head is left unchanged.

        Parameters
        ----------
        data
            One flight with the model's input columns.
        from_s
            Time (s, the flight's clock) at which online adaptation starts.
        """
        self.check_fitted()
        s = data.states()
        u = model_inputs(self, data)  # the control space of `sysid.models.controlspace`
        dt = data.dt_s
        t = data.frame["t"].to_numpy()
        n = len(s)
        meas = np.zeros((n, 6))
        meas[:-1] = np.diff(s[:, [3, 4, 5, 9, 10, 11]], axis=0) / dt
        basis, y = self._standard_rows(s, u, meas)
        y = y[:, :3]
        head = self.head_[:, :3].copy()
        n_b = basis.shape[1]
        prior = self.head_cov_ if self.head_cov_ is not None else np.eye(n_b) / self.ridge
        first = int(np.searchsorted(t, from_s))
        m0 = max(first - 1, 0)
        resid = y[:m0] - basis[:m0] @ head
        noise = np.var(resid, axis=0) if m0 > 10 else np.ones(3)
        noise = np.maximum(noise, 1e-4)
        # Each output's column: covariance in that output's noise units.
        cov = np.repeat(prior[None], 3, axis=0) * noise[:, None, None]
        walk = self.head_walk**2 * dt * np.eye(n_b)
        tracked = np.zeros((n, 3))
        for i in range(n):
            j = i - 2  # meas[j] = (s[j + 1] - s[j]) / dt: samples up to i - 1 only
            if i >= first and j >= 0 and t[j + 1] >= from_s:
                phi = basis[j]
                cov = cov + walk
                p_phi = cov @ phi  # (3, n_b)
                gain = p_phi / (p_phi @ phi + noise)[:, None]
                head = head + gain.T * (y[j] - phi @ head)
                cov = cov - gain[:, :, None] * p_phi[:, None, :]
            tracked[i] = basis[i] @ head
        st = self.normalisation_
        out = self.derivative(s, u)
        frozen = basis @ self.head_[:, :3]
        out[:, 3:6] += (tracked - frozen) * st["target_std"][:3]
        return OnlinePrediction(out, np.full((n, 3), np.nan), np.full((n, 3), np.nan), from_s)

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        fields, weights = super()._to_record()
        fields["state"]["heads"] = {
            "conditions": list(self.condition_names_),
            "per_condition": self.condition_heads_,
            "pooled": self.pooled_head_,
            "units": "standardised residual per basis function; last row the constant",
        }
        return fields, weights

    def _set_record(self, record: dict[str, Any], weights: dict[str, np.ndarray] | None) -> None:
        super()._set_record(record, weights)
        heads = record["state"]["heads"]
        self.condition_names_ = list(heads["conditions"])
        self.condition_heads_ = np.asarray(heads["per_condition"], dtype=float)
        self.pooled_head_ = np.asarray(heads["pooled"], dtype=float)
        self.head_ = self.pooled_head_.copy()
        self.head_cov_ = None

    def __deepcopy__(self, memo: dict[int, Any]) -> NNAdaptive:
        # The net and the physics are shared read-only; only the head changes on adaptation.
        new = copy.copy(self)
        new.head_ = np.array(self.head_, dtype=float)
        return new


class _Critic:
    """DAIML's discriminator: a small net classifying ``phi`` by its training condition."""

    def __init__(self, n_basis: int, n_conditions: int, learning_rate: float) -> None:
        self.net = torch.nn.Sequential(
            torch.nn.Linear(n_basis, 32), torch.nn.ReLU(), torch.nn.Linear(32, n_conditions)
        )
        self.optimiser = torch.optim.Adam(self.net.parameters(), lr=learning_rate)

    def step(self, bases: list[torch.Tensor], labels: list[torch.Tensor]) -> torch.Tensor:
        """Train the critic one step on detached ``phi``; return its loss on ``phi`` itself
        (differentiable in the basis, for the representation's adversarial term)."""
        phi, label = torch.cat(bases), torch.cat(labels)
        self.optimiser.zero_grad(set_to_none=True)
        torch.nn.functional.cross_entropy(self.net(phi.detach()), label).backward()
        self.optimiser.step()
        for p in self.net.parameters():
            p.requires_grad_(False)
        loss = torch.nn.functional.cross_entropy(self.net(phi), label)
        for p in self.net.parameters():
            p.requires_grad_(True)
        return loss


def _with_one(phi: torch.Tensor) -> torch.Tensor:
    """``[phi, 1]``: the basis with the constant appended."""
    return torch.cat([phi, torch.ones(phi.shape[:-1] + (1,), dtype=phi.dtype)], dim=-1)


def _ridge(basis: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """Ridge least-squares head ``(k, q)`` of targets ``(n, q)`` on a basis ``(n, k)``."""
    gram = basis.T @ basis + ridge * np.eye(basis.shape[1])
    return np.linalg.solve(gram, basis.T @ y)


def _ridge_torch(basis: torch.Tensor, y: torch.Tensor, ridge: float) -> torch.Tensor:
    gram = basis.T @ basis + ridge * torch.eye(basis.shape[1], dtype=basis.dtype)
    return torch.linalg.solve(gram, basis.T @ y)


def _sequential_loss(
    net: GroupMLP, sets: list[tuple[torch.Tensor, torch.Tensor]], ridge: float
) -> float:
    """Mean loss of heads fitted on each set's first half (in time), scored on its second."""
    total = 0.0
    with torch.no_grad():
        for x, y in sets:
            half = len(x) // 2
            head = _ridge_torch(_with_one(net(x[:half])), y[:half], ridge)
            total += float(torch.mean((_with_one(net(x[half:])) @ head - y[half:]) ** 2))
    return total / len(sets)


__all__ = ["NNAdaptive"]
