"""Shared test configuration: float64 everywhere, deterministic CPU runs."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# OpenBLAS threads spin while waiting and stall small LU factorizations on a busy 2-core machine
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxsharp  # noqa: E402,F401
