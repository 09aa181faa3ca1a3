"""A numpy forward pass for the package's small MLPs (expert policies, the learners' rollout
policy snapshot).

Applying an expert must not need torch: it is stored as plain weight matrices and evaluated
here; the PPO learners evaluate their policy here too, per env step, where a framework call
costs ten times more. ``torch.nn.Linear`` stores ``weight`` as ``(out, in)``; so do we.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (np.tanh(0.5 * x) + 1.0)  # overflow-free logistic


#: Activation name -> numpy function; the names are those stored in file metadata.
ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "sigmoid": _sigmoid,
    "identity": lambda x: x,
}


class NumpyMLP:
    """``x -> act_n(W_n ... act_1(W_1 x + b_1) ... + b_n)`` with numpy.

    Args:
        weights: per layer, an ``(out, in)`` matrix.
        biases: per layer, an ``(out,)`` vector.
        activations: per layer, a name from :data:`ACTIVATIONS`.
        dtype: the precision of the weights and the computation (float64 by default;
            float32 is the precision of the torch / JAX modules the weights come from).
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        activations: Sequence[str],
        dtype=np.float64,
    ):
        if not (len(weights) == len(biases) == len(activations)):
            raise ValueError(
                f"expected as many weights, biases and activations, got {len(weights)}, "
                f"{len(biases)} and {len(activations)}"
            )
        unknown = [a for a in activations if a not in ACTIVATIONS]
        if unknown:
            raise ValueError(f"unknown activations {unknown}; expected one of {list(ACTIVATIONS)}")
        #: The layers as given: ``(out, in)`` weights, biases and activation names.
        self.weights = [np.asarray(w) for w in weights]
        self.biases = [np.asarray(b) for b in biases]
        self.activations = list(activations)
        # Transposed once so the forward pass is x @ W.
        self._layers = [
            (np.ascontiguousarray(w.T, dtype=dtype), np.asarray(b, dtype=dtype), ACTIVATIONS[a])
            for w, b, a in zip(weights, biases, activations, strict=True)
        ]

    @property
    def in_features(self) -> int:
        """Size of the input."""
        return self._layers[0][0].shape[0]

    @property
    def out_features(self) -> int:
        """Size of the output."""
        return self._layers[-1][0].shape[1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Evaluate a batch ``(n, in_features)`` (or one ``(in_features,)`` input)."""
        for weight, bias, act in self._layers:
            x = act(x @ weight + bias)
        return x
