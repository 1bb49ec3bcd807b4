"""Analytic Jacobians of the network families' derivative, batched over rows, in numpy.

SCP linearises a network model at every node of every window (`sysid.trajopt`), thousands of
rows per call. Torch autograd does it with one backward pass per output of the whole
derivative (twelve, six of them kinematics, each through both nets); here each net's
Jacobian with respect to its own features is the product of its weight matrices and the
slopes of its units, taken backwards from its three outputs (one matrix product per layer for
all rows), and the kinematics' Jacobian is written out. `NetworkModel.jacobians` chains them
with the features' Jacobian; ``tests/models/test_nn_jacobians.py`` holds them to autograd's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysid.rigid_body import euler_rate_partials

# torch's softplus(z, beta, threshold=30) is z itself where beta z > 30 (`smoothed_forward`).
SOFTPLUS_THRESHOLD = 30.0

Layers = Sequence[tuple[np.ndarray, np.ndarray]]


def mlp_input_jacobian(
    nets: Sequence[tuple[np.ndarray, Layers]], x: np.ndarray, sharpness: float | None = None
) -> np.ndarray:
    """d y / d x ``(n, outputs, features)`` of nets side by side (`GroupMLP`) at rows `x`.

    Parameters
    ----------
    nets
        Each net as its feature indices and its linear layers' ``(weight, bias)``, a ReLU (or
        softplus) between two layers (`sysid.models.nn._numpy_layers`).
    x
        Normalised features ``(n, features)``.
    sharpness
        None for the ReLU nets; else each ReLU is ``softplus(beta z) / beta`` with ``beta`` =
        `sharpness` (`sysid.models.nn.smoothed_forward`), whose slope is ``sigmoid(beta z)``.
        A ReLU's slope at exactly zero is 0, as in torch.
    """
    n = len(x)
    blocks = []
    for index, layers in nets:
        h = x[:, index]
        slopes = []
        for weight, bias in layers[:-1]:
            z = h @ weight.T + bias
            if sharpness is None:
                slope = (z > 0.0).astype(float)
                h = z * slope
            else:
                # softplus(t) / beta = (max(t, 0) + log1p(e)) / beta and its slope sigmoid(t),
                # from one e = exp(-|t|); linear above torch's threshold
                t = sharpness * z
                e = np.exp(-np.abs(t))
                slope = np.where(t >= 0.0, 1.0, e) / (1.0 + e)
                h = (np.maximum(t, 0.0) + np.log1p(e)) / sharpness
                linear = t > SOFTPLUS_THRESHOLD
                slope[linear] = 1.0
                h[linear] = z[linear]
            slopes.append(slope)
        out = layers[-1][0]  # (outputs, width)
        n_out = len(out)
        jac = np.broadcast_to(out, (n, *out.shape))
        for (weight, _), slope in zip(reversed(layers[:-1]), reversed(slopes), strict=True):
            # one matrix product for all rows and outputs: (n outputs, width) @ (width, below)
            jac = ((jac * slope[:, None, :]).reshape(n * n_out, -1) @ weight).reshape(n, n_out, -1)
        full = np.zeros((n, n_out, x.shape[1]))
        full[:, :, index] = jac
        blocks.append(full)
    return np.concatenate(blocks, axis=1)


def kinematics_jacobian(s: np.ndarray) -> np.ndarray:
    """d/ds ``(n, 12, 12)`` of the kinematics ``p_dot = v``, ``euler_dot = E(roll, pitch) w``
    (`sysid.models.nn.kinematics`), the other rows zero.

    Parameters
    ----------
    s
        States ``(n, 12)``, in the order of `DynamicsModel.derivative`.
    """
    n = len(s)
    e_mat, d_e = euler_rate_partials(s[:, 6:9])
    a = np.zeros((n, 12, 12))
    a[:, 0:3, 3:6] = np.eye(3)
    a[:, 6:9, 6:9] = np.einsum("nkij,nj->nik", d_e, s[:, 9:12])
    a[:, 6:9, 9:12] = e_mat
    return a
