"""Training of the network families: eq. 7 of the seed paper with Adam and early stopping.

The loss is the mean squared error of the normalised dynamic targets (each of ``d_vx .. d_vz,
d_wx .. d_wz`` standardised by its training mean and standard deviation) on normalised inputs.
Training is seeded and reproducible (`torch.manual_seed` inside `torch.random.fork_rng`, so the
caller's generator is left alone; minibatches drawn from a seeded `torch.Generator`), runs on
the CPU in float32 with minibatches of many samples (no per-sample Python loop), respects
`torch.set_num_threads` unless ``n_threads`` is given, and stops early when the validation loss
has not improved by a fraction ``min_improvement`` for ``patience`` epochs, keeping the best
weights; the Adam step shrinks by
``lr_decay`` whenever the validation loss stalls for a quarter of that.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from sysid.models.base import DYNAMIC_INDEX
from sysid.progress import ProgressCallback, emit

# Where `train_network` reports each epoch (stage ``epoch``, with the validation loss): set by
# `training_progress` around a fit, so the model contract (``fit(train, val=...)``) is kept.
_EPOCH_PROGRESS: contextvars.ContextVar[tuple[ProgressCallback, str] | None] = (
    contextvars.ContextVar("sysid_epoch_progress", default=None)
)


@contextlib.contextmanager
def training_progress(progress: ProgressCallback | None, item: str = "") -> Iterator[None]:
    """Report the epochs of every network trained inside the block to `progress`.

    Parameters
    ----------
    progress
        Called with a `sysid.progress.ProgressEvent` of stage ``epoch`` after each epoch
        (``done`` the epoch, ``total`` the epoch limit, ``info`` the train and validation
        losses); None reports nothing.
    item
        The events' ``item`` (the family being fitted).
    """
    token = _EPOCH_PROGRESS.set(None if progress is None else (progress, item))
    try:
        yield
    finally:
        _EPOCH_PROGRESS.reset(token)


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser settings: epochs, minibatch size (None: full batch), Adam step, stopping."""

    max_epochs: int = 300
    batch_size: int | None = 512
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    patience: int = 30
    lr_decay: float = 0.5
    min_improvement: float = 1e-3
    seed: int = 0
    n_threads: int | None = None


@dataclass
class TrainingCurve:
    """Loss per epoch (normalised MSE), the epoch whose weights were kept, and why it stopped."""

    epoch: list[int] = field(default_factory=list)
    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = 0
    stopped: str = ""

    def to_dict(self) -> dict[str, object]:
        return {
            "epoch": self.epoch,
            "train_loss": self.train_loss,
            "val_loss": self.val_loss,
            "best_epoch": self.best_epoch,
            "stopped": self.stopped,
            "loss": "mean squared error of the standardised targets (seed paper eq. 7)",
        }


class GroupMLP(nn.Module):
    """Several ReLU MLPs side by side, each reading its own subset of the input features.

    Parameters
    ----------
    n_features
        Width of the (normalised) feature vector.
    groups
        One ``(feature_indices, n_outputs, hidden_sizes)`` per net; outputs are concatenated in
        group order.
    """

    def __init__(
        self, n_features: int, groups: Sequence[tuple[Sequence[int], int, Sequence[int]]]
    ) -> None:
        super().__init__()
        self.n_features = n_features
        self.groups = [(list(map(int, i)), int(o), list(map(int, h))) for i, o, h in groups]
        self._index = [torch.tensor(i, dtype=torch.long) for i, _, _ in self.groups]
        nets = []
        for inputs, n_out, hidden in self.groups:
            layers: list[nn.Module] = []
            width = len(inputs)
            for h in hidden:
                layers += [nn.Linear(width, h), nn.ReLU()]
                width = h
            layers.append(nn.Linear(width, n_out))
            nets.append(nn.Sequential(*layers))
        self.nets = nn.ModuleList(nets)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat(
            [net(x.index_select(-1, idx)) for net, idx in zip(self.nets, self._index, strict=True)],
            dim=-1,
        )

    def architecture(self) -> dict[str, object]:
        return {
            "n_features": self.n_features,
            "groups": [{"inputs": i, "outputs": o, "hidden": h} for i, o, h in self.groups],
        }

    @classmethod
    def from_architecture(cls, arch: dict[str, object]) -> GroupMLP:
        groups = [(g["inputs"], g["outputs"], g["hidden"]) for g in arch["groups"]]  # type: ignore[index, union-attr]
        return cls(int(arch["n_features"]), groups)  # type: ignore[arg-type]


@contextlib.contextmanager
def seeded(seed: int, n_threads: int | None = None) -> Iterator[None]:
    """Seed torch inside a forked generator state, and optionally set the thread count."""
    previous = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        if n_threads is not None:
            torch.set_num_threads(n_threads)
        try:
            yield
        finally:
            if n_threads is not None:
                torch.set_num_threads(previous)


def train_network(
    build: Callable[[], nn.Module],
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_val: np.ndarray,
    y_val: np.ndarray,
    config: TrainConfig,
) -> tuple[nn.Module, TrainingCurve]:
    """Build a net with the seeded generator and fit it to normalised arrays.

    Parameters
    ----------
    build
        Makes the untrained net (its initial weights come from the seeded generator).
    x_train, y_train
        Normalised features ``(n, k)`` and targets ``(n, q)``.
    x_val, y_val
        Normalised validation arrays; empty arrays fall back to the training loss.

    Returns
    -------
    The net with the weights of the epoch of least validation loss, and the training curve.
    """
    curve = TrainingCurve()
    with seeded(config.seed, config.n_threads):
        net = build().float()
        xt = torch.as_tensor(x_train, dtype=torch.float32)
        yt = torch.as_tensor(y_train, dtype=torch.float32)
        has_val = len(x_val) > 0
        xv = torch.as_tensor(x_val, dtype=torch.float32)
        yv = torch.as_tensor(y_val, dtype=torch.float32)
        optimiser = torch.optim.Adam(
            net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        # Shrink the step when the validation loss stalls, well before early stopping.
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimiser,
            factor=config.lr_decay,
            patience=max(config.patience // 4, 1),
            threshold=config.min_improvement,
        )
        generator = torch.Generator().manual_seed(config.seed)
        n = len(xt)
        batch = n if config.batch_size is None else min(int(config.batch_size), n)
        n_batches = math.ceil(n / batch)
        stopping = EarlyStopping(
            net,
            curve,
            max_epochs=config.max_epochs,
            patience=config.patience,
            min_improvement=config.min_improvement,
        )
        for epoch in range(1, config.max_epochs + 1):
            net.train()
            order = torch.randperm(n, generator=generator)
            total = 0.0
            for b in range(n_batches):
                idx = order[b * batch : (b + 1) * batch]
                optimiser.zero_grad(set_to_none=True)
                loss = torch.mean((net(xt[idx]) - yt[idx]) ** 2)
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(idx)
            net.eval()
            with torch.no_grad():
                train_loss = total / n
                val_loss = float(torch.mean((net(xv) - yv) ** 2)) if has_val else train_loss
            if config.lr_decay < 1.0:
                scheduler.step(val_loss)
            if stopping.should_stop(epoch, train_loss, val_loss):
                break
        stopping.restore()
    return net, curve


class EarlyStopping:
    """The bookkeeping of a training loop's epochs, shared by every network family: the
    loss curve, the per-epoch progress (`training_progress`), the best weights so far, and
    the stop on a non-finite loss or after `patience` epochs without improvement.

    Parameters
    ----------
    net
        The network being trained; its best weights are kept and restored.
    curve
        The curve to fill (epochs, losses, best epoch, why it stopped).
    max_epochs
        The epoch budget, for the progress and the curve's default stop reason.
    patience
        Epochs without a relative improvement of `min_improvement` before stopping.
    min_improvement
        Relative decrease of the validation loss that counts as an improvement.
    stage
        The progress events' stage: ``epoch`` for one-step training, ``rollout`` for the
        multi-step stage, so that each has its own count.
    """

    def __init__(
        self,
        net: nn.Module,
        curve: TrainingCurve,
        *,
        max_epochs: int,
        patience: int,
        min_improvement: float,
        stage: str = "epoch",
    ) -> None:
        self.net, self.curve, self.stage = net, curve, stage
        self.max_epochs, self.patience, self.min_improvement = max_epochs, patience, min_improvement
        self.best, self.since_best = math.inf, 0
        self.best_state = self._state()
        curve.stopped = f"max_epochs ({max_epochs})"

    def _state(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def should_stop(self, epoch: int, train_loss: float, val_loss: float) -> bool:
        """Record an epoch's losses; whether training stops here.

        Parameters
        ----------
        epoch
            The epoch just finished, from 1.
        train_loss, val_loss
            Its mean training loss and its validation loss (the training loss without
            validation data).
        """
        curve = self.curve
        curve.epoch.append(epoch)
        curve.train_loss.append(train_loss)
        curve.val_loss.append(val_loss)
        reporter = _EPOCH_PROGRESS.get()
        if reporter is not None:
            losses = {"train_loss": train_loss, "val_loss": val_loss}
            emit(reporter[0], self.stage, reporter[1], "ran", epoch, self.max_epochs, losses)
        if not math.isfinite(train_loss):
            curve.stopped = f"non-finite loss at epoch {epoch}"
            return True
        if val_loss < self.best * (1.0 - self.min_improvement):
            self.best, self.since_best, curve.best_epoch = val_loss, 0, epoch
            self.best_state = self._state()
            return False
        self.since_best += 1
        if self.since_best >= self.patience:
            curve.stopped = f"early stopping: no improvement for {self.patience} epochs"
            return True
        return False

    def restore(self) -> None:
        """Load the best weights into the network and put it in evaluation mode."""
        self.net.load_state_dict(self.best_state)
        self.net.eval()


# -- multi-step (rollout) training -----------------------------------------------------------


@dataclass(frozen=True)
class RolloutConfig:
    """Multi-step training after the one-step stage (`train_rollout`): the horizon in steps,
    the epochs (each `windows_per_epoch` windows drawn afresh, in minibatches), the Adam step,
    early stopping on the validation windows at the full horizon; `one_step_weight` adds the
    one-step loss of the start rows (`rollout_loss`)."""

    steps: int
    max_epochs: int = 20
    windows_per_epoch: int = 2048
    batch_size: int = 128
    learning_rate: float = 3e-4
    patience: int = 6
    min_improvement: float = 1e-3
    max_val_windows: int = 1024
    one_step_weight: float = 0.0
    seed: int = 0
    n_threads: int | None = None


@dataclass(frozen=True)
class RolloutData:
    """Windows of one set of flights: the states ``(N, 12)``, lagged inputs ``(N, m)`` and
    derivative targets ``(N, 12)`` of every flight end to end, and the rows where a window of
    `steps` steps may start (every row of the window inside one flight and kept)."""

    states: torch.Tensor
    inputs: torch.Tensor
    targets: torch.Tensor
    starts: torch.Tensor
    steps: int

    @classmethod
    def from_flights(
        cls,
        flights: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
        steps: int,
    ) -> RolloutData:
        """Windows of `steps` steps from ``(states, lagged inputs, targets, keep)`` per flight.

        Parameters
        ----------
        flights
            Per flight its states ``(n, 12)``, its inputs through the model's lag ``(n, m)``,
            its derivative targets ``(n, 12)`` and which rows may be used ``(n,)`` (bool).
        steps
            The horizon ``H``: a window holds rows ``k .. k + H``.
        """
        states, inputs, targets, starts, offset = [], [], [], [], 0
        for s, u, d, keep in flights:
            n = len(s)
            if n > steps:
                # a start is valid when its H + 1 rows are all kept
                run = np.convolve(keep.astype(int), np.ones(steps + 1, int), mode="valid")
                starts.append(offset + np.flatnonzero(run == steps + 1))
            states.append(s)
            inputs.append(u)
            targets.append(d)
            offset += n
        width = inputs[0].shape[1] if inputs else 0
        return cls(
            torch.as_tensor(np.concatenate(states) if states else np.zeros((0, 12))),
            torch.as_tensor(np.concatenate(inputs) if inputs else np.zeros((0, width))),
            torch.as_tensor(np.concatenate(targets) if targets else np.zeros((0, 12))),
            torch.as_tensor(np.concatenate(starts) if starts else np.zeros(0, int)),
            steps,
        )

    def error_scale(self, dt_s: float) -> torch.Tensor:
        """Per state, the RMS of naive-cv's error after the full horizon over these windows
        (position on the start velocity, every other state held): how much each state moves
        beyond what is already known at the start, so every state weighs alike in the loss."""
        k = self.starts
        s0, s1 = self.states[k], self.states[k + self.steps]
        err = s1 - s0
        err[:, 0:3] -= s0[:, 3:6] * self.steps * dt_s
        err[:, 6:9] = _wrap(err[:, 6:9])
        rms = torch.sqrt(torch.mean(err**2, dim=0))
        return torch.where(rms > 1e-6, rms, torch.ones_like(rms))


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


Derivative = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def rollout_loss(
    derivative: Derivative,
    data: RolloutData,
    starts: torch.Tensor,
    steps: int,
    dt_s: float,
    scale: torch.Tensor,
    one_step: tuple[float, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Mean over windows and steps ``1 .. steps`` of the squared scaled state error of an
    explicit Euler rollout ``s[n+1] = s[n] + f(s[n], u[n]) dt`` from the logged state at each
    start, with the logged (lagged) inputs; Euler angles compared modulo 2 pi. With
    `one_step`, plus its weight times the one-step loss at the start rows: the mean squared
    error of the six accelerations against the targets, each divided by its scale.

    Parameters
    ----------
    derivative
        ``f(s, u)``: state derivative ``(b, 12)`` of states ``(b, 12)`` and inputs ``(b, m)``,
        differentiable in the weights being trained.
    data
        The flights' rows.
    starts
        Rows of ``data`` where the windows start ``(b,)``.
    steps
        Horizon of the rollout (at most ``data.steps``).
    dt_s
        Step of the data and of the integration (s).
    scale
        Per state error scale ``(12,)`` (`RolloutData.error_scale`).
    one_step
        ``(weight, scale)``: the one-step term's weight and the accelerations' scale ``(6,)``
        (the training targets' standard deviations); None for no one-step term.
    """
    rows = starts[:, None] + torch.arange(steps + 1)
    truth, u = data.states[rows], data.inputs[rows]
    s = truth[:, 0]
    extra = torch.zeros((), dtype=s.dtype)
    if one_step is not None and one_step[0] > 0:
        weight, target_scale = one_step
        d_err = (derivative(s, u[:, 0]) - data.targets[starts])[:, list(DYNAMIC_INDEX)]
        extra = weight * torch.mean((d_err / target_scale) ** 2)
    total = torch.zeros((), dtype=s.dtype)
    for h in range(steps):
        s = s + dt_s * derivative(s, u[:, h])
        err = s - truth[:, h + 1]
        err = torch.cat([err[:, 0:6], _wrap(err[:, 6:9]), err[:, 9:12]], dim=1)
        total = total + torch.mean((err / scale) ** 2)
    return total / steps + extra


def train_rollout(
    net: nn.Module,
    derivative: Derivative,
    train: RolloutData,
    val: RolloutData,
    dt_s: float,
    config: RolloutConfig,
    target_scale: torch.Tensor | None = None,
) -> tuple[nn.Module, TrainingCurve]:
    """Train `net` (in place, float64) on the multi-step loss `rollout_loss`.

    The horizon grows 1, 2, 4, ... up to ``config.steps`` over the first epochs (a
    curriculum: a long rollout of a net trained one step ahead can drift far, and its
    gradient with it); each epoch draws ``windows_per_epoch`` training windows with a seeded
    generator. Early stopping (`EarlyStopping`) watches the loss at the full horizon on up to
    ``max_val_windows`` validation windows (the training windows when there are none),
    evenly spaced, and the best weights are kept; the epoch before any step counts as epoch 0.

    Parameters
    ----------
    net
        The network, trained one step ahead; `derivative` must read its weights.
    derivative
        The model's state derivative through `net` (`rollout_loss`).
    train, val
        Training and validation windows (`RolloutData.from_flights`).
    dt_s
        Step of the data (s).
    config
        Horizon, epochs and optimiser settings.
    target_scale
        The accelerations' scale ``(6,)`` of the one-step term (``config.one_step_weight``).
    """
    curve = TrainingCurve()
    if len(train.starts) == 0:
        curve.stopped = "no window of the rollout horizon in the training flights"
        return net, curve
    check = val if len(val.starts) else train
    pick = np.linspace(0, len(check.starts) - 1, min(config.max_val_windows, len(check.starts)))
    val_starts = check.starts[np.unique(pick.round().astype(int))]
    scale = train.error_scale(dt_s)
    one_step = None if target_scale is None else (config.one_step_weight, target_scale)

    def val_loss() -> float:
        net.eval()
        with torch.no_grad():
            loss = rollout_loss(derivative, check, val_starts, config.steps, dt_s, scale, one_step)
            return float(loss)

    with seeded(config.seed, config.n_threads):
        optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
        generator = torch.Generator().manual_seed(config.seed)
        stopping = EarlyStopping(
            net,
            curve,
            max_epochs=config.max_epochs,
            patience=config.patience,
            min_improvement=config.min_improvement,
            stage="rollout",
        )
        first = val_loss()
        stopping.should_stop(0, first, first)
        for epoch in range(1, config.max_epochs + 1):
            horizon = min(config.steps, 2 ** (epoch - 1))
            net.train()
            pick = torch.randint(
                len(train.starts), (config.windows_per_epoch,), generator=generator
            )
            total = 0.0
            for b in range(0, len(pick), config.batch_size):
                starts = train.starts[pick[b : b + config.batch_size]]
                optimiser.zero_grad(set_to_none=True)
                loss = rollout_loss(derivative, train, starts, horizon, dt_s, scale, one_step)
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(starts)
            if stopping.should_stop(epoch, total / len(pick), val_loss()):
                break
        stopping.restore()
    return net, curve
