"""Hybrid model: the grey-box physics plus a small net that learns the residual accelerations.

The grey-box part (`sysid.models.greybox.GreyBox`, hyperparameters in ``greybox``) is fitted
first; the net is then trained, like the network families, on what it leaves unexplained of
``d_vx .. d_vz, d_wx .. d_wz``. Its features are ``[v, w, sin(euler), cos(euler), u...]`` with
the inputs through the grey-box's motor lag, which is the hybrid's ``input_lag_s_``. The
derivative is the grey-box's plus the residual; Jacobians are the grey-box's analytic ones plus
the net's from torch autograd.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from sysid.dataset import FlightDataset
from sysid.models.base import InputSpec
from sysid.models.greybox import GreyBox
from sysid.models.nn import NetworkModel


class HybridModel(NetworkModel):
    """Grey-box physics plus a residual ReLU net.

    Parameters
    ----------
    greybox
        Keyword arguments of the `GreyBox` part (None: its defaults).
    hidden
        Hidden layer sizes of the residual net (default ``(32, 32)``).
    max_epochs, batch_size, learning_rate, weight_decay, patience, val_fraction, seed,
    skip_saturated, use_vbat, n_threads, rollout_steps, rollout_epochs,
    rollout_one_step_weight
        As for `sysid.models.nn.BansalNN`; the multi-step loss rolls out the whole hybrid,
        the grey-box's derivative with its analytic Jacobians as its gradient (`_Physics`).
    """

    name = "hybrid"
    hidden_default = (32, 32)
    kinds = GreyBox.kinds  # the grey-box part decides (attitude setpoints included)
    net_kinematics = False  # the grey-box's derivative and Jacobians carry the kinematics

    def __init__(
        self,
        greybox: Mapping[str, Any] | None = None,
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
        rollout_steps: int = 25,
        rollout_epochs: int = 20,
        rollout_one_step_weight: float = 0.0,
    ) -> None:
        super().__init__(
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
            rollout_steps=rollout_steps,
            rollout_epochs=rollout_epochs,
            rollout_one_step_weight=rollout_one_step_weight,
        )
        self.greybox = greybox

    def groups(self, spec: InputSpec) -> list[tuple[list[int], int, list[int]]]:
        return [(list(range(12 + len(spec.columns))), 6, self._hidden())]

    def _prepare(
        self, train: Sequence[FlightDataset], val: Sequence[FlightDataset], spec: InputSpec
    ) -> None:
        physics = GreyBox(**dict(self.greybox or {}))
        physics.fit(train, val=val)
        self._set_physics(physics)

    def _set_physics(self, physics: GreyBox) -> None:
        self.physics_ = physics
        self._physics_index = [self.input_columns_.index(c) for c in physics.input_columns_]
        lag = np.zeros(len(self.input_columns_))
        lag[self._physics_index] = physics.input_lag_s_
        self.input_lag_s_ = lag

    def _base_derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.physics_.derivative(s, u[:, self._physics_index])

    def _base_derivative_torch(self, s: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return _Physics.apply(s, u, self)

    def _torch_derivative(
        self, s: torch.Tensor, u: torch.Tensor, net: torch.nn.Module | None = None
    ) -> torch.Tensor:
        dyn = self._net_dynamics(s, u, net)
        zeros = torch.zeros(dyn.shape[:-1] + (3,), dtype=dyn.dtype)
        return torch.cat([zeros, dyn[..., 0:3], zeros, dyn[..., 3:6]], dim=-1)

    def _assemble_one(self, s: np.ndarray, u: np.ndarray, dynamics: np.ndarray) -> np.ndarray:
        # the grey-box's derivative plus the residual net's accelerations
        out = np.array(self.physics_.derivative_one(s, u[self._physics_index]), dtype=float)
        out[3:6] += dynamics[0:3]
        out[9:12] += dynamics[3:6]
        return out

    def jacobians(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic grey-box Jacobians plus the residual net's from autograd.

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
        a_net, b_net = self._net_jacobians(s, u)
        a_phys, b_phys = self.physics_.jacobians(s, u[:, self._physics_index])
        b = b_net.copy()
        b[:, :, self._physics_index] += b_phys
        return a_net + a_phys, b

    # -- storage ------------------------------------------------------------------------
    def _to_record(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        fields, weights = super()._to_record()
        physics_fields, _ = self.physics_._to_record()
        p = self.physics_
        fields["coefficients"] = physics_fields["coefficients"]
        fields["stderr_method"] = physics_fields["stderr_method"]
        fields["state"]["greybox"] = {
            "hyperparameters": p.get_params(),
            "input_columns": list(p.input_columns_),
            "control_kind": p.control_kind_,
            "input_lag_s": list(map(float, p.input_lag_s_)),
            **physics_fields,
        }
        return fields, weights

    def _set_record(self, record: dict[str, Any], weights: dict[str, np.ndarray] | None) -> None:
        nested = record["state"]["greybox"]
        self._set_physics(GreyBox.from_record(nested, record.get("control_normalisation")))
        super()._set_record(record, weights)


class _Physics(torch.autograd.Function):
    """The hybrid's grey-box derivative of states ``(b, 12)`` as a torch function: the value
    from `GreyBox.derivative`, the gradient in the states from its analytic Jacobians ``A``
    (none in the inputs, which are logged, not trained)."""

    @staticmethod
    def forward(ctx: Any, s: torch.Tensor, u: torch.Tensor, model: HybridModel) -> torch.Tensor:
        s_np = s.detach().numpy()
        u_np = u.detach().numpy()[:, model._physics_index]
        a, _ = model.physics_.jacobians(s_np, u_np)
        ctx.save_for_backward(torch.as_tensor(a, dtype=s.dtype))
        return torch.as_tensor(model.physics_.derivative(s_np, u_np), dtype=s.dtype)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:
        (a,) = ctx.saved_tensors
        return torch.einsum("bi,bij->bj", grad, a), None, None


__all__ = ["HybridModel"]
