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


def strong_floats(tree):
    """``tree`` with Python floats and weakly typed float arrays made strong float64 arrays:
    ``eqx.filter_jit`` keys its cache on both (a Python float is static, a weak type is part
    of the signature), so a value written ``2e-4`` or ``jnp.asarray(2e-4)`` would otherwise
    compile again where an array leaf ran before."""
    def one(x):
        if isinstance(x, float) or (eqx.is_inexact_array(x) and x.weak_type):
            return jnp.asarray(x, jnp.float64)
        return x

    return jax.tree_util.tree_map(one, tree)


def jit_entry(fn):
    jitted = eqx.filter_jit(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        args = jax.tree_util.tree_map(_promote, args)
        kwargs = {k: jax.tree_util.tree_map(_promote, v) for k, v in kwargs.items()}
        return jitted(*args, **kwargs)

    wrapper.jitted = jitted
    return wrapper
