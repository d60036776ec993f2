"""The persistent compilation cache that ``import jaxsharp`` turns on (jaxsharp._cache).

Each configuration is checked in a fresh interpreter, so this session's own cache settings
(the tests share the user's cache directory) are never changed.
"""

import json
import os
import subprocess
import sys

from jaxsharp._cache import default_cache_dir

# in the child: import jaxsharp, compile one program, report the cache settings and the files
_CHILD = """
import json, os
import jax, jax.numpy as jnp
import jaxsharp
jax.jit(lambda x: jnp.sin(x) @ x)(jnp.ones((3, 3))).block_until_ready()
d = jax.config.jax_compilation_cache_dir
print(json.dumps({"dir": d,
                  "min_compile_time_s": jax.config.jax_persistent_cache_min_compile_time_secs,
                  "min_entry_size_bytes": jax.config.jax_persistent_cache_min_entry_size_bytes,
                  "entries": sorted(os.listdir(d)) if d and os.path.isdir(d) else None}))
"""


def _child(**env):
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("JAXSHARP_", "JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    clean["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", _CHILD], env=clean | env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"stderr": out.stderr}


def test_cache_on_by_default_in_jaxsharp_cache_dir(tmp_path):
    cache = tmp_path / "cache"
    res = _child(JAXSHARP_CACHE_DIR=str(cache))
    assert res["dir"] == str(cache)
    assert res["min_compile_time_s"] == 0.0 and res["min_entry_size_bytes"] == -1
    assert any(name.startswith("jit_") and name.endswith("-cache") for name in res["entries"])
    again = _child(JAXSHARP_CACHE_DIR=str(cache))  # a second process finds the same entries
    assert again["entries"] == res["entries"]


def test_cache_off(tmp_path):
    cache = tmp_path / "cache"
    res = _child(JAXSHARP_CACHE_DIR=str(cache), JAXSHARP_COMPILATION_CACHE="0")
    assert res["dir"] is None and res["entries"] is None
    assert not cache.exists()


def test_users_own_jax_cache_dir_wins(tmp_path):
    own, ours = tmp_path / "own", tmp_path / "ours"
    res = _child(JAX_COMPILATION_CACHE_DIR=str(own), JAXSHARP_CACHE_DIR=str(ours))
    assert res["dir"] == str(own)
    assert res["min_compile_time_s"] == 1.0  # JAX's default: jaxsharp left the settings alone
    assert not ours.exists()


def test_default_directory():
    assert default_cache_dir({"XDG_CACHE_HOME": "/x"}) == os.path.join("/x", "jaxsharp", "jax")
    assert default_cache_dir({"JAXSHARP_CACHE_DIR": "/y/c", "XDG_CACHE_HOME": "/x"}) == "/y/c"
    assert default_cache_dir({}) == os.path.join(os.path.expanduser("~"), ".cache", "jaxsharp",
                                                 "jax")


def test_unusable_directory_warns_and_leaves_cache_off(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    res = _child(JAXSHARP_CACHE_DIR=str(blocker / "cache"))
    assert res["dir"] is None
    assert "cannot be created or written" in res["stderr"]


def test_entry_keys_do_not_depend_on_the_cache_directory(tmp_path):
    """The same program has the same key in any directory (jaxsharp._cache.XLA_CACHES), so a
    cache copied or moved elsewhere is still found."""
    a = _child(JAXSHARP_CACHE_DIR=str(tmp_path / "a"))["entries"]
    b = _child(JAXSHARP_CACHE_DIR=str(tmp_path / "elsewhere" / "b"))["entries"]
    assert a and a == b
