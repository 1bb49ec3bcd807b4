"""Neural-network families: Bansal et al. (2016) and a deeper variant.

Both learn only the dynamics: the linear accelerations ``v_dot`` and the angular accelerations
``w_dot``. Position and Euler-angle rates come from kinematics, ``p_dot = v`` and
``euler_dot = E(roll, pitch) w``, never learned.

``nn-bansal`` (the seed paper's baseline): two nets, each one hidden layer of 100 ReLU,

    f_v     ([v, w, sin(euler), cos(euler), u1])            13 inputs -> v_dot
    f_omega ([v, w, sin(euler), cos(euler), u2, u3, u4])    15 inputs -> w_dot

for wrench controls. For motor commands (and attitude setpoints) there is no thrust/moment
split of the inputs, so both nets take every control column, e.g. 12 + 4 inputs for a quad.
Exogenous inputs (``vbat``) go to both nets.

``nn-deep``: two nets of four hidden layers of 128 ReLU, f_v and f_omega, each on
``[p, v, euler, w, u...]``. The paper also learns f_p; here ``p_dot = v`` is kinematics, which a
net can only approximate.

Inputs and targets are standardised with the training statistics (kept in model.json); the
weights are float32 in ``weights.safetensors`` and evaluated in float64, the plain nets in
numpy (`NetworkModel._numpy_dynamics`: torch's per-layer overhead is most of a rollout step's
cost). Jacobians are analytic, for all rows at once (`sysid.models.nn_jacobians`: the nets'
weight products backwards from their outputs, the features' Jacobian by forward mode, the
kinematics written out); `NetworkModel._autograd_jacobians` (torch autograd through the whole
derivative) is the reference and nn-adaptive's path, `network_jacobians_per_row` the
row-by-row one. `NetworkModel.smoothed_jacobians` are those of the same weights with each
ReLU a softplus of a given sharpness (`smoothed_forward`): the linearisation the SCP of a
piecewise-linear network uses (`sysid.trajopt.solver`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, ClassVar, Self

import numpy as np
import torch

from sysid.dataset import FlightDataset
from sysid.frames import euler_rate_matrix
from sysid.input_lag import apply_input_lag
from sysid.models.base import (
    DYNAMIC_INDEX,
    DynamicsModel,
    FlightArrays,
    InputSpec,
    check_sample_count,
    dataset_hash,
    flight_arrays,
    resolve_inputs,
    split_flights,
    stack_rows,
)
from sysid.models.capabilities import SmoothedJacobians
from sysid.models.nn_jacobians import kinematics_jacobian, mlp_input_jacobian
from sysid.models.nn_lag import LagChoice, choose_input_lag
from sysid.models.training import (
    GroupMLP,
    RolloutConfig,
    RolloutData,
    TrainConfig,
    train_network,
    train_rollout,
)

NETWORK_KINDS = ("motors", "wrench_si", "wrench_normalised", "attitude_thrust")
_STD_FLOOR = 1e-8


def kinematics(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``p_dot = v`` and ``euler_dot = E(roll, pitch) w`` for states ``(..., 12)``."""
    roll, pitch = s[..., 6], s[..., 7]
    w0, w1, w2 = s[..., 9], s[..., 10], s[..., 11]
    sr, cr = torch.sin(roll), torch.cos(roll)
    tp, cp = torch.tan(pitch), torch.cos(pitch)
    euler_dot = torch.stack(
        [w0 + sr * tp * w1 + cr * tp * w2, cr * w1 - sr * w2, (sr * w1 + cr * w2) / cp], dim=-1
    )
    return s[..., 3:6], euler_dot


def assemble(s: torch.Tensor, dynamics: torch.Tensor) -> torch.Tensor:
    """Full derivative ``(..., 12)`` from kinematics and the dynamic part ``(..., 6)``."""
    p_dot, euler_dot = kinematics(s)
    return torch.cat([p_dot, dynamics[..., 0:3], euler_dot, dynamics[..., 3:6]], dim=-1)


class NetworkModel(DynamicsModel, SmoothedJacobians):
    """Shared machinery of the network families: features, training, autograd, storage.

    Subclasses define `features` (torch, differentiable) and `groups` (which features each
    net reads); `HybridModel` adds a physics part through `_base_derivative`.
    """

    # before issue 21: no rollout stage; the lag as given (none by default)
    legacy_hyperparameters: ClassVar[dict[str, Any]] = {"rollout_steps": 0, "input_lag_s": 0.0}

    hidden_default: ClassVar[tuple[int, ...]] = (100,)
    kinds: ClassVar[tuple[str, ...]] = NETWORK_KINDS
    # `_torch_derivative` holds the kinematics of `assemble` beside the nets (`HybridModel`:
    # no, its physics has them)
    net_kinematics: ClassVar[bool] = True
    # how the input lag was found (`_prepare`); None: a folder written before it was recorded
    lag_choice_: LagChoice | None = None
    identification_: dict[str, Any] | None = None

    def __init__(
        self,
        hidden: Sequence[int] | None = None,
        max_epochs: int = 300,
        batch_size: int | None = 512,
        learning_rate: float = 1e-3,
        weight_decay: float = 0.0,
        patience: int = 30,
        val_fraction: float = 0.2,
        seed: int = 0,
        skip_saturated: bool = True,
        use_vbat: bool | None = None,
        n_threads: int | None = None,
        input_lag_s: float | str = 0.0,
        rollout_steps: int = 25,
        rollout_epochs: int = 20,
        rollout_one_step_weight: float = 0.0,
    ) -> None:
        self.hidden = hidden
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.patience = patience
        self.val_fraction = val_fraction
        self.seed = seed
        self.skip_saturated = skip_saturated
        self.use_vbat = use_vbat
        self.n_threads = n_threads
        self.input_lag_s = input_lag_s
        self.rollout_steps = rollout_steps
        self.rollout_epochs = rollout_epochs
        self.rollout_one_step_weight = rollout_one_step_weight

    # -- family hooks -------------------------------------------------------------------
    def features(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Features ``(..., k)`` from states ``(..., 12)`` and inputs ``(..., m)``.

        Parameters
        ----------
        s
            States ``(..., 12)`` as torch tensors, in the order of `DynamicsModel.derivative`.
        u
            Inputs ``(..., m)`` through the input lag, in the order of `input_columns`.
        """
        euler = s[..., 6:9]
        return torch.cat([s[..., 3:6], s[..., 9:12], torch.sin(euler), torch.cos(euler), u], dim=-1)

    def groups(self, spec: InputSpec) -> list[tuple[list[int], int, list[int]]]:
        """Which features each net reads: one ``(feature_indices, n_outputs, hidden_sizes)``
        per net (`GroupMLP`); the nets' outputs, concatenated in order, are the six
        accelerations ``d_vx d_vy d_vz d_wx d_wy d_wz`` (their residuals for the hybrid).

        Parameters
        ----------
        spec
            The inputs the model takes: control kind and columns, then exogenous columns.
        """
        raise NotImplementedError

    def _hidden(self) -> list[int]:
        return list(self.hidden_default if self.hidden is None else self.hidden)

    def _prepare(
        self, train: Sequence[FlightDataset], val: Sequence[FlightDataset], spec: InputSpec
    ) -> None:
        """Set what the dynamics need before the net is trained: the input lag, given or
        estimated (`sysid.models.nn_lag`; the hybrid: its physics)."""
        choice = choose_input_lag(
            self.name, self.input_lag_s, spec.control_kind, train, val, self.skip_saturated
        )
        self._set_lag_choice(choice)
        if choice.lag_s > 0:
            lag = np.zeros(len(spec.columns))
            lag[: len(spec.control_columns)] = choice.lag_s
            self.input_lag_s_ = lag
        else:
            self.input_lag_s_ = None

    def _set_lag_choice(self, choice: LagChoice | None) -> None:
        """Keep how the input lag was found (`lag_choice_`) and say it in ``identification_``,
        which the fit summary prints (`sysid.fit.identification_notes`)."""
        self.lag_choice_ = choice
        self.identification_ = None if choice is None else {"findings": [choice.why]}

    def _base_derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The part of the derivative ``(n, 12)`` not from the net (None: kinematics only)."""
        return None

    def _torch_derivative(
        self, s: torch.Tensor, u: torch.Tensor, net: torch.nn.Module | None = None
    ) -> torch.Tensor:
        """The net's part of the derivative ``(..., 12)``: kinematics plus learned dynamics
        (through `net`, the fitted ``net_`` when None)."""
        return assemble(s, self._net_dynamics(s, u, net))

    def _base_derivative_torch(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor | None:
        """`_base_derivative` as a differentiable torch function of the states (None: none),
        for the multi-step loss."""
        return None

    # -- fitting ------------------------------------------------------------------------
    def _config(self) -> TrainConfig:
        return TrainConfig(
            max_epochs=self.max_epochs,
            batch_size=self.batch_size,
            learning_rate=self.learning_rate,
            weight_decay=self.weight_decay,
            patience=self.patience,
            seed=self.seed,
            n_threads=self.n_threads,
        )

    def _arrays(self, flights: list[FlightArrays]) -> tuple[np.ndarray, np.ndarray]:
        rows = stack_rows(flights, self.input_lag_s_)
        if rows.n == 0:
            return np.zeros((0, self.n_features_)), np.zeros((0, 6))
        x = self._features_np(rows.states, rows.inputs)
        y = rows.targets[:, list(DYNAMIC_INDEX)]
        base = self._base_derivative(rows.states, rows.inputs)
        if base is not None:
            y = y - base[:, list(DYNAMIC_INDEX)]
        return x, y

    def _features_np(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.features(torch.as_tensor(s), torch.as_tensor(u)).numpy()

    def fit(self, train: Sequence[FlightDataset], *, val: Sequence[FlightDataset] = ()) -> Self:
        """Train on `train`, stopping early on `val` (or the last `val_fraction` of each
        training flight when `val` is empty).

        Parameters
        ----------
        train
            Training flights, with derivative targets (``d_<state>`` columns) and one control kind.
        val
            Validation flights, same vehicle and control kind; may be empty.

        Raises
        ------
        FitError
            Control kind ``none`` or mixed kinds, too few samples, or non-finite data.
        """
        started = time.perf_counter()
        spec = resolve_inputs(
            train, val, family=self.name, kinds=self.kinds, use_vbat=self.use_vbat
        )
        flights = flight_arrays(
            train, spec.columns, family=self.name, skip_saturated=self.skip_saturated
        )
        if val:
            val_flights = flight_arrays(
                val, spec.columns, family=self.name, skip_saturated=self.skip_saturated
            )
        else:
            flights, val_flights = split_flights(flights, self.val_fraction, self.seed)
        self.control_kind_ = spec.control_kind
        self.input_columns_ = spec.columns
        self.control_normalisation_ = spec.normalisation
        self._prepare(train, val, spec)
        self.n_features_ = int(
            self.features(
                torch.zeros(1, 12, dtype=torch.float64),
                torch.zeros(1, len(spec.columns), dtype=torch.float64),
            ).shape[-1]
        )
        groups = self.groups(spec)
        x, y = self._arrays(flights)
        xv, yv = self._arrays(val_flights)
        n_params = sum(p.numel() for p in GroupMLP(self.n_features_, groups).parameters())
        # Networks are over-parameterised by design: ask for a tenth of a sample per weight.
        check_sample_count(self.name, len(x), n_params // 10, 6)
        x_mean, x_std = x.mean(axis=0), x.std(axis=0)
        x_std = np.where(x_std > _STD_FLOOR, x_std, 1.0)
        y_mean, y_std = y.mean(axis=0), y.std(axis=0)
        y_std = np.where(y_std > _STD_FLOOR, y_std, 1.0)
        self.normalisation_ = {
            "feature_mean": x_mean,
            "feature_std": x_std,
            "target_mean": y_mean,
            "target_std": y_std,
        }
        net, curve = train_network(
            lambda: GroupMLP(self.n_features_, groups),
            (x - x_mean) / x_std,
            (y - y_mean) / y_std,
            (xv - x_mean) / x_std if len(xv) else xv,
            (yv - y_mean) / y_std if len(yv) else yv,
            self._config(),
        )
        self._set_net(net)
        self.training_curve_ = curve.to_dict()
        if self.rollout_steps > 0:
            net, rollout_curve = self._train_rollout(net, flights, val_flights)
            self._set_net(net)
            self.training_curve_["rollout"] = rollout_curve.to_dict() | {
                "loss": f"mean squared scaled state error of {self.rollout_steps}-step Euler "
                "rollouts (sysid.models.training.rollout_loss)"
            }
        self.training_data_ = [dataset_hash(ds) for ds in train]
        self.fit_time_s_ = time.perf_counter() - started
        return self

    def _train_rollout(
        self, net: GroupMLP, flights: list[FlightArrays], val_flights: list[FlightArrays]
    ) -> tuple[GroupMLP, Any]:
        """Train the one-step-trained `net` further on `rollout_steps`-step rollouts of the
        whole derivative (`sysid.models.training.train_rollout`), in float64; the float32
        net of the kept weights and the curve."""

        def data(fl: list[FlightArrays]) -> RolloutData:
            lag = self.input_lag_s_
            rows = [
                (f.states, apply_input_lag(f.inputs, f.dt_s, lag), f.targets, f.keep) for f in fl
            ]
            return RolloutData.from_flights(rows, self.rollout_steps)

        net64 = GroupMLP.from_architecture(net.architecture()).double()
        net64.load_state_dict({k: v.double() for k, v in net.state_dict().items()})

        def derivative(s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            out = self._torch_derivative(s, u, net64)
            base = self._base_derivative_torch(s, u)
            return out if base is None else out + base

        config = RolloutConfig(
            steps=self.rollout_steps,
            max_epochs=self.rollout_epochs,
            one_step_weight=self.rollout_one_step_weight,
            seed=self.seed,
            n_threads=self.n_threads,
        )
        target_std = torch.as_tensor(self.normalisation_["target_std"], dtype=torch.float64)
        net64, curve = train_rollout(
            net64, derivative, data(flights), data(val_flights), flights[0].dt_s, config, target_std
        )
        net32 = GroupMLP.from_architecture(net.architecture()).float()
        net32.load_state_dict({k: v.float() for k, v in net64.state_dict().items()})
        net32.eval()
        return net32, curve

    def _set_net(self, net: GroupMLP) -> None:
        self.net32_ = net
        self.net_ = GroupMLP.from_architecture(net.architecture()).double()
        self.net_.load_state_dict({k: v.double() for k, v in net.state_dict().items()})
        self.net_.eval()
        for p in self.net_.parameters():
            p.requires_grad_(False)
        self._layers_np = None  # `derivative_one`'s copy, built at its first call
        self._stats = {
            k: torch.as_tensor(np.asarray(v, dtype=float)) for k, v in self.normalisation_.items()
        }

    # -- evaluation ---------------------------------------------------------------------
    def _net_dynamics(
        self, s: torch.Tensor, u: torch.Tensor, net: torch.nn.Module | None = None
    ) -> torch.Tensor:
        st = self._stats
        x = (self.features(s, u) - st["feature_mean"]) / st["feature_std"]
        net = self.net_ if net is None else net
        sharpness = getattr(self, "_sharpness", None)
        y = net(x) if sharpness is None else smoothed_forward(net, x, sharpness)
        return y * st["target_std"] + st["target_mean"]

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``(n, 12)`` from states ``(n, 12)`` and inputs ``(n, m)``.

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """
        s, u = self._check_arrays(s, u)
        if self._plain_nets():
            # The nets in numpy (`_numpy_dynamics`): a rollout step of a few dozen windows pays
            # torch's per-layer overhead more than the products themselves.
            out = np.zeros((len(s), 12))
            out[:, list(DYNAMIC_INDEX)] = self._numpy_dynamics(s, u)
            if self.net_kinematics:
                out[:, 0:3] = s[:, 3:6]
                out[:, 6:9] = np.einsum(
                    "nij,nj->ni", euler_rate_matrix(s[:, 6], s[:, 7]), s[:, 9:12]
                )
        else:
            with torch.no_grad():
                # Copies: datasets hand out read-only views, which torch refuses to wrap.
                out = self._torch_derivative(torch.tensor(s), torch.tensor(u)).numpy()
        base = self._base_derivative(s, u)
        return out if base is None else out + base

    def _plain_nets(self) -> bool:
        """The net part is the plain nets, unsmoothed (not nn-adaptive's head): what the numpy
        evaluation (`_numpy_dynamics`) and Jacobians (`_net_jacobians`) compute."""
        plain = type(self)._net_dynamics is NetworkModel._net_dynamics
        return plain and getattr(self, "_sharpness", None) is None

    def _numpy_dynamics(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`_net_dynamics` of rows ``(n, 12)``, ``(n, m)`` (or one row) with the nets' layers in
        numpy on their float64 weights: the same values to rounding."""
        if getattr(self, "_layers_np", None) is None:
            self._layers_np = _numpy_layers(self.net_)
        st = self.normalisation_
        with torch.no_grad():
            # copies: torch refuses to wrap the read-only views datasets hand out
            x = self.features(torch.tensor(s), torch.tensor(u)).numpy()
        x = (x - st["feature_mean"]) / st["feature_std"]
        outs = []
        for index, layers in self._layers_np:
            h = x[..., index]
            for weight, bias in layers[:-1]:
                h = np.maximum(h @ weight.T + bias, 0.0)
            weight, bias = layers[-1]
            outs.append(h @ weight.T + bias)
        return np.concatenate(outs, axis=-1) * st["target_std"] + st["target_mean"]

    def derivative_one(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """`derivative` of one state ``(12,)`` and input ``(m,)`` (a rollout's step): the nets'
        layers in numpy on their float64 weights, the same values to rounding. torch's
        per-call overhead is most of a one-row evaluation (nn-deep: 120 us a row against
        60), and MPC evaluates a horizon row by row. A family whose net part is not the plain
        nets (nn-adaptive's head), or a smoothed forward, takes `derivative`.

        Parameters
        ----------
        s
            One state ``(12,)``, as a row of the states of `derivative`.
        u
            One lagged input ``(m,)``, as a row of the inputs of `derivative`.
        """
        if not self._plain_nets():
            return super().derivative_one(s, u)
        s = np.asarray(s, dtype=float)
        u = np.asarray(u, dtype=float)
        dyn = self._numpy_dynamics(s[None], u[None])[0]
        return self._assemble_one(s, u, dyn)

    def _assemble_one(self, s: np.ndarray, u: np.ndarray, dynamics: np.ndarray) -> np.ndarray:
        """The full derivative ``(12,)`` of one row from the learned dynamics ``(6,)``: the
        numpy twin of `assemble` (kinematics, `sysid.frames.euler_rate_matrix`)."""
        out = np.empty(12)
        out[0:3] = s[3:6]
        out[3:6] = dynamics[0:3]
        out[6:9] = euler_rate_matrix(s[6:7], s[7:8])[0] @ s[9:12]
        out[9:12] = dynamics[3:6]
        return out

    def _net_jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The net part's ``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``: the features'
        Jacobian (autograd, a small graph) times the nets' own, analytic in numpy
        (`sysid.models.nn_jacobians`), plus the kinematics'. A family whose net part is not
        the plain nets (nn-adaptive's head) takes `_autograd_jacobians`."""
        if type(self)._net_dynamics is not NetworkModel._net_dynamics:
            return self._autograd_jacobians(s, u)
        if getattr(self, "_layers_np", None) is None:
            self._layers_np = _numpy_layers(self.net_)
        n, n_s = s.shape
        st = self.normalisation_

        def features(row: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            out = self.features(row[:n_s], row[n_s:])
            return out, out

        z = torch.cat([torch.as_tensor(s), torch.as_tensor(u)], dim=1)
        # forward mode over the few inputs of a row, vectorised over the rows
        d_feats, feats = torch.func.vmap(torch.func.jacfwd(features, has_aux=True))(z)
        d_feats = d_feats.numpy() / st["feature_std"][None, :, None]
        x = (feats.numpy() - st["feature_mean"]) / st["feature_std"]
        d_net = mlp_input_jacobian(self._layers_np, x, getattr(self, "_sharpness", None))
        jac = np.zeros((n, 12, z.shape[1]))
        jac[:, list(DYNAMIC_INDEX)] = (d_net * st["target_std"][None, :, None]) @ d_feats
        if self.net_kinematics:
            jac[:, :, :n_s] += kinematics_jacobian(s)
        return jac[:, :, :n_s], np.ascontiguousarray(jac[:, :, n_s:])

    def _autograd_jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`_net_jacobians` by torch autograd through the whole derivative: one forward pass
        over all rows and one batched backward pass per output (``is_grads_batched``), two to
        four times faster than `torch.func.vmap` of `torch.func.jacrev` on these small nets;
        the reference the analytic Jacobians are tested against."""
        n_s = s.shape[1]
        z = torch.cat([torch.as_tensor(s), torch.as_tensor(u)], dim=1).requires_grad_(True)
        with torch.enable_grad():
            out = self._torch_derivative(z[:, :n_s], z[:, n_s:])
            n_out = out.shape[1]
            seeds = torch.eye(n_out, dtype=z.dtype)[:, None, :].expand(n_out, len(z), n_out)
            (grads,) = torch.autograd.grad(out, z, seeds, is_grads_batched=True)
        jac = grads.permute(1, 0, 2).numpy()  # (n, outputs, states + inputs)
        return np.ascontiguousarray(jac[:, :, :n_s]), np.ascontiguousarray(jac[:, :, n_s:])

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A`` ``(n, 12, 12)`` and ``B`` ``(n, 12, m)``, analytic (`_net_jacobians`).

        Parameters
        ----------
        s
            States ``(n, 12)``: x y z (m, world NED), vx vy vz (m/s, world NED), roll pitch yaw
            (rad, ZYX Euler of body FRD in NED), wx wy wz (rad/s, body FRD).
        u
            Inputs ``(n, m)`` in the order of `input_columns` (controls, then exogenous signals
            such as ``vbat`` in V), already through the model's input lag (`model_inputs`).
        """
        s, u = self._check_arrays(s, u)
        return self._net_jacobians(s, u)

    def smoothed_jacobians(
        self, s: np.ndarray, u: np.ndarray, sharpness: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """`jacobians` of the network with each ReLU replaced by ``softplus(beta z) / beta``
        (`smoothed_forward`), ``beta`` = `sharpness`: the slopes of the piecewise-linear
        dynamics averaged over a width of about ``1 / beta`` of each unit's (normalised)
        pre-activation. The model itself, `derivative` included, is unchanged.

        Parameters
        ----------
        s
            States ``(n, 12)``, as for `jacobians`.
        u
            Inputs ``(n, m)``, as for `jacobians`.
        sharpness
            ``beta`` (> 0); as it grows the result tends to `jacobians` away from the kinks.
        """
        if not sharpness > 0:
            raise ValueError(f"{self.name}: smoothing sharpness must be > 0, got {sharpness}")
        self._sharpness = float(sharpness)
        try:
            return self.jacobians(s, u)
        finally:
            self._sharpness = None

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        weights = {k: v.detach().float().numpy() for k, v in self.net32_.state_dict().items()}
        fields = {
            "normalisation": self.normalisation_,
            "training_curve": self.training_curve_,
            "coefficients": {},
            "state": {"architecture": self.net32_.architecture(), "n_features": self.n_features_},
        }
        choice = getattr(self, "lag_choice_", None)
        if choice is not None:
            fields["state"]["input_lag"] = choice.to_dict()
            fields["identification"] = self.identification_  # the report's notes
        return fields, weights

    def _set_record(self, record: dict[str, Any], weights: dict[str, np.ndarray] | None) -> None:
        if weights is None:
            from sysid.models.base import ModelFileError

            raise ModelFileError(f"{self.name}: model.json names no weights file")
        st = record["state"]
        if "input_lag" in st:
            self._set_lag_choice(LagChoice.from_dict(st["input_lag"]))
        self.n_features_ = int(st["n_features"])
        self.normalisation_ = {
            k: np.asarray(v, dtype=float) for k, v in record["normalisation"].items()
        }
        self.training_curve_ = record.get("training_curve")
        net = GroupMLP.from_architecture(st["architecture"]).float()
        net.load_state_dict({k: torch.as_tensor(v) for k, v in weights.items()})
        net.eval()
        self._set_net(net)


def smoothed_forward(net: GroupMLP, x: torch.Tensor, sharpness: float) -> torch.Tensor:
    """`GroupMLP.forward` with each ReLU replaced by ``softplus(beta z) / beta``, ``beta`` =
    `sharpness` (the same weights): a smooth function within ``log(2) / beta`` of each unit's
    ReLU output, whose derivatives average the ReLU's step over a width of about ``1 / beta``.

    Parameters
    ----------
    net
        The network.
    x
        Normalised features ``(..., n_features)``.
    sharpness
        ``beta`` (> 0).
    """
    outs = []
    for seq, idx in zip(net.nets, net._index, strict=True):
        z = x.index_select(-1, idx)
        for layer in seq:
            if isinstance(layer, torch.nn.ReLU):
                z = torch.nn.functional.softplus(z, beta=sharpness, threshold=30.0)
            else:
                z = layer(z)
        outs.append(z)
    return torch.cat(outs, dim=-1)


def network_jacobians_per_row(
    model: NetworkModel, s: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The net part's Jacobians one row at a time with `torch.func.jacrev`: the unbatched
    reference that the batched `NetworkModel._net_jacobians` is tested and timed against.

    Parameters
    ----------
    model
        A fitted network model.
    s, u
        States ``(n, 12)`` and lagged inputs ``(n, m)``, as for `NetworkModel.jacobians`.
    """
    jac = torch.func.jacrev(model._torch_derivative, argnums=(0, 1))
    rows = [jac(torch.as_tensor(s[i]), torch.as_tensor(u[i])) for i in range(len(s))]
    return (
        np.stack([a.numpy() for a, _ in rows]),
        np.stack([b.numpy() for _, b in rows]),
    )


class BansalNN(NetworkModel):
    """Bansal et al. (2016): one hidden layer of 100 ReLU each for f_v and f_omega.

    Parameters
    ----------
    hidden
        Hidden layer sizes of each net (default ``(100,)``, the paper's).
    max_epochs, batch_size, learning_rate, weight_decay, patience
        Adam and early stopping (`sysid.models.training.TrainConfig`); ``batch_size=None``
        trains full batch.
    val_fraction
        Tail of each training flight held out for early stopping when no `val` is given.
    seed
        Seed of the initial weights and minibatch order.
    skip_saturated
        Leave out samples flagged ``saturated``.
    use_vbat
        Use ``vbat`` as an input: True requires it, None uses it where every flight has it.
    n_threads
        torch threads while training (None: leave `torch.get_num_threads` as set).
    input_lag_s
        First-order lag (s) of the control inputs, applied before the nets (a net has no
        memory, so it cannot learn a motor lag); 0, the paper's choice and the default, for
        none. ``"auto"`` estimates it from the training flights, the motor lag of an
        equation-error grey-box fit, or none where the data do not identify it
        (`sysid.models.nn_lag`; model.json's ``state.input_lag`` says which). Not the default:
        on unseen NanoBench trajectories it made the 0.5 s attitude error worse (README,
        "The networks' input lag").
    rollout_steps
        After the one-step training, train on open-loop rollouts of this many steps (default
        25, 0.25 s at 100 Hz; 0, the paper's choice, for one-step targets only): from start
        points along the training
        flights, explicit Euler at the data's step with the logged inputs, the loss the
        mean squared state error scaled per state (`sysid.models.training.train_rollout`),
        horizon 1, 2, 4, ... up to this, early stopping on the validation flights' rollouts.
    rollout_epochs
        Epoch limit of that stage (each 2048 windows).
    rollout_one_step_weight
        Weight of the one-step loss (of the standardised accelerations at the windows'
        start rows) added to that stage's loss; 0 for the rollout loss alone.
    """

    name = "nn-bansal"

    def groups(self, spec: InputSpec) -> list[tuple[list[int], int, list[int]]]:
        state = list(range(12))
        n_ctrl = len(spec.control_columns)
        exo = [12 + n_ctrl + i for i in range(len(spec.exogenous_columns))]
        if spec.control_kind in ("wrench_si", "wrench_normalised"):
            lin, ang = state + [12] + exo, state + [13, 14, 15] + exo
        else:
            lin = ang = state + list(range(12, 12 + n_ctrl)) + exo
        return [(lin, 3, self._hidden()), (ang, 3, self._hidden())]


class DeepNN(NetworkModel):
    """Four hidden layers of 128 ReLU for f_v and f_omega on ``[p, v, euler, w, u...]``.

    Parameters are those of `BansalNN`; ``hidden`` defaults to ``(128, 128, 128, 128)``.
    """

    name = "nn-deep"
    hidden_default = (128, 128, 128, 128)

    def features(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.cat([s, u], dim=-1)

    def groups(self, spec: InputSpec) -> list[tuple[list[int], int, list[int]]]:
        every = list(range(12 + len(spec.columns)))
        return [(every, 3, self._hidden()), (every, 3, self._hidden())]


def _numpy_layers(
    net: GroupMLP,
) -> list[tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]]:
    """Each net of `net` as its feature indices and its linear layers' ``(weight, bias)``
    (numpy views of the float64 weights; a ReLU between two layers)."""
    return [
        (
            index.numpy(),
            [
                (m.weight.detach().numpy(), m.bias.detach().numpy())
                for m in seq
                if isinstance(m, torch.nn.Linear)
            ],
        )
        for seq, index in zip(net.nets, net._index, strict=True)
    ]
