"""Radial basis function networks, eq (1), with the adaptive laws of eqs (25)-(27).

``xi_n(x) = exp(-|x - mu_n|^2 / lambda_n^2)``, ``f_hat(x) = W_hat xi(x)``.
The paper gives scalar centres mu_n = -10, -8, ..., 10 and lambda_n = 15 (section V); a scalar
centre stands for the vector mu_n (1, ..., 1) in the input space.
"""

from __future__ import annotations

import math
from operator import mul

import numpy as np

#: nu of eqs (25)-(27), the root of nu = exp(-(nu + 1)). With it, the robust term's
#: residual obeys 0 <= |a| - a tanh(nu a / mu) <= mu for all a (Polycarpou & Ioannou's
#: bound 0 <= |a| - a tanh(a/eps) <= 0.2785 eps with eps = mu / nu).
TANH_BOUND = 0.2784645427610738


def tanh_bound_residual(a: np.ndarray, mu: float) -> np.ndarray:
    """Return |a| - a tanh(nu a / mu), what the robust term leaves over (<= mu)."""
    return np.abs(a) - a * np.tanh(TANH_BOUND * a / mu)


class RBFNetwork:
    """Gaussian basis functions with scalar centres and widths (one output).

    Parameters
    ----------
    centres : (k,) centre value of each node (the same in every input dimension)
    widths : (k,) lambda_n of each node (> 0)
    n_inputs : int
        Input dimension p.
    """

    def __init__(self, centres: np.ndarray, widths: np.ndarray, n_inputs: int) -> None:
        self.centres = np.asarray(centres, dtype=float)
        self.widths = np.asarray(widths, dtype=float)
        self.n_inputs = n_inputs
        self._inv_w2 = 1.0 / self.widths ** 2
        # |x - mu 1|^2 = |x|^2 - 2 mu sum(x) + p mu^2: three scalars per call (hot path)
        self._c2 = n_inputs * self.centres ** 2

    @property
    def n_nodes(self) -> int:
        """Number of hidden nodes k."""
        return len(self.centres)

    def basis(self, x: np.ndarray | list[float]) -> np.ndarray:
        """xi(x), the (k,) vector of eq (1)."""
        sq = math.fsum(v * v for v in x)
        total = math.fsum(x)
        return np.exp(-(sq - 2.0 * total * self.centres + self._c2) * self._inv_w2)


class RBFBank:
    """Networks sharing their centres and widths, evaluated together (one ``exp`` per call).

    NACFB has one network per actuated channel (u, q, r) with the same nodes and different
    inputs; row i of :meth:`basis` is ``networks[i].basis(inputs[i])``, element for element
    the same arithmetic (``test_rbf`` checks it bit for bit).
    """

    def __init__(self, networks: tuple[RBFNetwork, ...]) -> None:
        first = networks[0]
        for net in networks[1:]:
            if not (np.array_equal(net.centres, first.centres)
                    and np.array_equal(net.widths, first.widths)):
                raise ValueError('the networks of an RBFBank must share centres and widths')
        self.networks = tuple(networks)
        shape = (len(networks), first.n_nodes)
        self._centres = first.centres[None, :]
        self._c2 = np.array([[net.n_inputs] for net in networks]) * first.centres[None, :] ** 2
        # -1 / lambda_n^2, one row per network: -(a) b = a (-b) exactly, and same-shape
        # operands are cheaper for numpy than broadcast ones (the hot path)
        self._neg_inv_w2 = np.broadcast_to(-(1.0 / first.widths[None, :] ** 2), shape).copy()

    def basis(self, inputs: tuple[tuple[float, ...], ...]) -> np.ndarray:
        """xi(x_i) of eq (1) for each network i, as the rows of an (n, k) array."""
        fsum = math.fsum
        sq = np.array([fsum(map(mul, x, x)) for x in inputs])[:, None]
        twice = np.array([2.0 * fsum(x) for x in inputs])[:, None]
        return np.exp((sq - twice * self._centres + self._c2) * self._neg_inv_w2)


def adapt_weights(weights: np.ndarray, xi: np.ndarray, error: float, gain: float,
                  leakage: float) -> np.ndarray:
    """dW/dt of eqs (25)-(27): -lambda_w (error xi + delta W), sigma-modification."""
    return -gain * (error * xi + leakage * weights)


def adapt_bound(eta: float, error: float, gain: float, kappa: float, eta0: float) -> float:
    """D eta_hat/dt of eqs (25)-(27): lambda_eta (|error| - kappa (eta_hat - eta_0))."""
    return gain * (abs(error) - kappa * (eta - eta0))
