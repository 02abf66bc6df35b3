"""Backends for the batched parts of one tracking update over K targets in one image.

:func:`get_backend` ``("numpy" | "torch")`` returns a :class:`TrackingBackend`: the image
pyramid, the coarse templates' affine warps, the NCC search of K templates in K windows and the
affine Lucas-Kanade of K templates, each one call for all targets, with the per-target result
types of the numpy path.

* ``"numpy"`` (:class:`~rovertrack.tracking.backends.numpy_backend.NumpyBackend`): the
  single-target functions in a loop; the reference.
* ``"torch"`` (:class:`~rovertrack.tracking.backends.torch_backend.TorchBackend`): torch
  tensors on the CPU or a CUDA device, kornia's filters and warps; the same results within
  the tolerances of ``tests/tracking/test_backends.py`` (docs/benchmarks.md: its speed).

torch and kornia are the optional ``torch`` extra, imported only when the torch backend is
asked for (``rovertrack --help`` and the numpy path never import them).
"""

from __future__ import annotations

from typing import Any

from rovertrack.errors import ConfigError
from rovertrack.tracking.backends.base import BackendPyramid, TrackingBackend
from rovertrack.tracking.backends.numpy_backend import NumpyBackend, NumpyPyramid

__all__ = [
    "BACKENDS",
    "BackendPyramid",
    "NumpyBackend",
    "NumpyPyramid",
    "TrackingBackend",
    "get_backend",
]

#: The backend names :func:`get_backend` accepts.
BACKENDS = ("numpy", "torch")

_INSTALL = "pip install torch==2.13.0 kornia (or pip install 'rovertrack[torch]')"


def get_backend(name: str, *, device: str | None = None, dtype: str = "float32") -> Any:
    """The tracking backend called ``name``.

    Parameters
    ----------
    name : {"numpy", "torch"}
    device : str, optional
        torch only: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``; default CUDA when available.
    dtype : {"float32", "float64"}
        torch only: the tensors' type (float64 for comparisons with the numpy path).

    Returns
    -------
    TrackingBackend

    Raises
    ------
    ConfigError
        For an unknown name, options the backend does not take, or the torch backend
        without torch and kornia installed (the message says how to install them).

    Examples
    --------
    >>> get_backend("numpy").name
    'numpy'
    """
    if name == "numpy":
        if device is not None or dtype != "float32":
            msg = "backend numpy: device and dtype are options of the torch backend"
            raise ConfigError(msg)
        return NumpyBackend()
    if name == "torch":
        try:
            import kornia  # noqa: F401
            import torch  # noqa: F401
        except ImportError as err:
            msg = f"backend torch: needs torch and kornia ({err.name} is missing): {_INSTALL}"
            raise ConfigError(msg) from err
        from rovertrack.tracking.backends.torch_backend import TorchBackend

        return TorchBackend(device=device, dtype=dtype)
    msg = f"backend: expected one of {', '.join(BACKENDS)}, got {name!r}"
    raise ConfigError(msg)
