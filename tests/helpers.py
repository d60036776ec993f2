"""Test helpers shared by all test modules: finite differences, tree comparison, transforms."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

# XLA's cheapest optimisation level (LLVM -O0, its expensive passes off), for a test's own
# program that is compiled for one check and run a few times: compiling, not running, is then
# what it costs (test_system: a 30-step closed-loop march compiles in 49 s instead of ~150 s,
# its reverse mode in 144 s instead of 443 s). Not for library entry points: those programs are
# shared with the notebooks and the CLI through the persistent cache, and the options are part
# of the key.
CHEAP_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def tree_allclose(a, b, rtol=1e-10, atol=1e-12):
    """True when every array leaf of two pytrees agrees."""
    la, ta = jax.tree_util.tree_flatten(eqx.filter(a, eqx.is_array))
    lb, tb = jax.tree_util.tree_flatten(eqx.filter(b, eqx.is_array))
    if ta != tb:
        return False
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)
               for x, y in zip(la, lb, strict=True))


def finite_difference_jvp(fn, primals, tangents, eps=1e-6):
    """Central finite-difference JVP of ``fn`` at ``primals`` along ``tangents`` (pytrees)."""

    def shifted(sign):
        return jax.tree_util.tree_map(
            lambda p, t: p + sign * eps * t if eqx.is_inexact_array(p) else p, primals, tangents)

    plus = fn(*shifted(+1.0))
    minus = fn(*shifted(-1.0))
    return jax.tree_util.tree_map(lambda a, b: (a - b) / (2 * eps), plus, minus)


def random_like(key, tree):
    """Random normal pytree shaped like the inexact array leaves of ``tree`` (others zero)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    keys = jax.random.split(key, max(len(leaves), 1))
    out = [jax.random.normal(k, jnp.shape(x), dtype=jnp.result_type(x))
           if eqx.is_inexact_array(x) else x for k, x in zip(keys, leaves, strict=False)]
    return jax.tree_util.tree_unflatten(treedef, out)


def check_jvp_against_fd(fn, primals, key=None, rtol=1e-6, atol=1e-8, eps=1e-6):
    """Assert ``jax.jvp(fn)`` equals central finite differences along a random direction."""
    key = jax.random.PRNGKey(0) if key is None else key
    tangents = random_like(key, primals)
    _, jvp_ad = jax.jvp(fn, tuple(primals), tuple(tangents))
    jvp_fd = finite_difference_jvp(fn, primals, tangents, eps=eps)
    for x, y in zip(jax.tree_util.tree_leaves(jvp_ad), jax.tree_util.tree_leaves(jvp_fd),
                    strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def check_transforms(fn, batch_args, rtol=1e-12, atol=1e-12):
    """``jit(fn) == fn`` and ``vmap(fn)`` equals a stacked loop over the leading axis."""
    single = [jax.tree_util.tree_map(lambda x: x[0], a) for a in batch_args]
    np.testing.assert_allclose(np.asarray(jax.jit(fn)(*single)), np.asarray(fn(*single)),
                               rtol=rtol, atol=atol)
    n = jax.tree_util.tree_leaves(batch_args[0])[0].shape[0]
    looped = jnp.stack([fn(*[jax.tree_util.tree_map(lambda x, i=i: x[i], a) for a in batch_args])
                        for i in range(n)])
    np.testing.assert_allclose(np.asarray(jax.vmap(fn)(*batch_args)), np.asarray(looped),
                               rtol=rtol, atol=atol)
