"""Named flattening of pytrees of arrays: one flat vector, one name per entry.

A leaf at pytree path ``.q`` of shape ``(n, 6)`` gives the names ``q[0,0] ... q[n-1,5]``; a scalar
leaf at ``['alpha']`` gives ``alpha``; a bare array (empty path) takes the ``prefix``
(``x[3]``). Users may pass their own labels instead (:func:`make_layout`, ``names=``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["Layout", "make_layout"]


def _key_str(key) -> str:
    if isinstance(key, jax.tree_util.GetAttrKey):
        return "." + key.name
    if isinstance(key, jax.tree_util.DictKey):
        return "." + str(key.key)
    if isinstance(key, jax.tree_util.SequenceKey):
        return f"[{key.idx}]"
    if isinstance(key, jax.tree_util.FlattenedIndexKey):
        return f"[{key.key}]"
    return "." + str(key)


def _leaf_names(path: str, shape: tuple[int, ...]) -> list[str]:
    if not shape:
        return [path]
    return [f"{path}[{','.join(str(i) for i in idx)}]" for idx in np.ndindex(*shape)]


class Layout(eqx.Module):
    """How a pytree of float arrays maps to a flat vector, with a name for every entry.

    All fields are static (hashable), so a :class:`Layout` can sit inside jitted modules.
    ``ravel(tree) -> (n,)``, ``unravel(vec) -> tree``, ``index(name)``, ``indices(pattern)``
    (shell-style wildcards, e.g. ``'q[4,*]'``, or a compiled regex).
    """

    treedef: jax.tree_util.PyTreeDef = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    names: tuple[str, ...] = eqx.field(static=True)

    @property
    def size(self) -> int:
        return len(self.names)

    def ravel(self, tree) -> Float[Array, " n"]:
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        if treedef != self.treedef:
            raise ValueError(f"Layout.ravel: pytree structure {treedef} does not match the "
                             f"layout's {self.treedef}.")
        if not leaves:
            return jnp.zeros(0)
        return jnp.concatenate([jnp.ravel(jnp.asarray(x)) for x in leaves])

    def unravel(self, vec: Float[Array, " n"]):
        vec = jnp.asarray(vec)
        if vec.shape[-1:] != (self.size,):
            raise ValueError(f"Layout.unravel: expected a vector of length {self.size}, got "
                             f"shape {vec.shape}.")
        leaves, start = [], 0
        for shape in self.shapes:
            k = int(np.prod(shape, dtype=int))
            leaves.append(vec[..., start:start + k].reshape(vec.shape[:-1] + shape))
            start += k
        return jax.tree_util.tree_unflatten(self.treedef, leaves)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            close = [n for n in self.names if n.split("[")[0] == name.split("[")[0]][:5]
            raise KeyError(f"no entry named {name!r}; names look like {close or self.names[:5]}"
                           ) from None

    def indices(self, pattern) -> np.ndarray:
        """Indices of the names matching ``pattern`` (a shell wildcard string, a compiled regex,
        or a sequence of exact names)."""
        if isinstance(pattern, re.Pattern):
            hit = [i for i, n in enumerate(self.names) if pattern.search(n)]
        elif isinstance(pattern, str):
            # shell-style: * and ? are wildcards, everything else (brackets too) is literal
            rx = re.compile("".join(".*" if c == "*" else "." if c == "?" else re.escape(c)
                                    for c in pattern) + r"\Z")
            hit = [i for i, n in enumerate(self.names) if rx.match(n)]
        else:
            hit = [self.index(n) for n in pattern]
        return np.asarray(hit, dtype=int)


def make_layout(tree, prefix: str = "x", names: Sequence[str] | None = None) -> Layout:
    """A :class:`Layout` for ``tree`` (a pytree of float64 arrays or Python floats).

    Names come from the pytree paths (see the module docstring) unless ``names`` (one string per
    flat entry) is given. Raises ValueError for non-float leaves and float32 leaves.
    """
    with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    shapes, auto = [], []
    for path, leaf in with_path:
        arr = jnp.asarray(leaf)
        p = "".join(_key_str(k) for k in path).lstrip(".")
        if not jnp.issubdtype(arr.dtype, jnp.floating):
            raise ValueError(f"make_layout: leaf {p or prefix!r} has dtype {arr.dtype}; every "
                             "leaf of a state, input or output must be a float array (static "
                             "data belongs in eqx.field(static=True) or a closure).")
        if arr.dtype != jnp.float64:
            raise ValueError(f"make_layout: leaf {p or prefix!r} is {arr.dtype}; jaxsharp needs "
                             "float64 (jax.config.update('jax_enable_x64', True)).")
        shapes.append(tuple(arr.shape))
        auto.extend(_leaf_names(p if p else prefix, tuple(arr.shape)))
    if names is not None:
        names = tuple(str(n) for n in names)
        if len(names) != len(auto):
            raise ValueError(f"make_layout: {len(names)} names given for {len(auto)} entries "
                             f"of {prefix!r}.")
    else:
        names = tuple(auto)
    if len(set(names)) != len(names):
        raise ValueError(f"make_layout: names of {prefix!r} are not unique.")
    return Layout(treedef, tuple(shapes), names)
