"""Shared test configuration: float64 everywhere, deterministic CPU runs."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxsharp  # noqa: E402,F401
