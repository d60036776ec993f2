"""One jitted entry point per public function, with Python floats promoted to array leaves.

``eqx.filter_jit`` treats Python floats as static (a new value would recompile); physical
quantities are arrays in jaxsharp, so the wrapper turns every Python ``float`` argument into a
float64 array first. Python ``int``/``bool`` arguments (counts, switches) stay static.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp


def _promote(x):
    if isinstance(x, float):
        return jnp.asarray(x, dtype=jnp.float64)
    return x


def jit_entry(fn):
    jitted = eqx.filter_jit(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        args = jax.tree_util.tree_map(_promote, args)
        kwargs = {k: jax.tree_util.tree_map(_promote, v) for k, v in kwargs.items()}
        return jitted(*args, **kwargs)

    wrapper.jitted = jitted
    return wrapper
