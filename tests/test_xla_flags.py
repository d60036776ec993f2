"""The XLA flag that ``import jaxsharp`` adds to ``XLA_FLAGS`` (jaxsharp._xla)."""

import json
import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

from jaxsharp._xla import (
    CHEAP_FLAGS,
    FLAG,
    configure_xla_flags,
    march_jit_kwargs,
    prefer_cheap_compile,
)


def test_flag_added_to_empty_and_to_existing_flags():
    env = {}
    assert configure_xla_flags(env) and env["XLA_FLAGS"] == FLAG
    env = {"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"}
    assert configure_xla_flags(env)
    assert env["XLA_FLAGS"] == f"--xla_cpu_enable_fast_math=false {FLAG}"
    assert not configure_xla_flags(env) and env["XLA_FLAGS"].count(FLAG) == 1  # added once


def test_users_choice_and_off_switch_are_kept():
    own = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert not configure_xla_flags(own)
    assert own["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    for off in ("0", "false", "No", " off "):
        env = {"JAXSHARP_XLA_FLAGS": off}
        assert not configure_xla_flags(env) and "XLA_FLAGS" not in env


def test_march_compile_level():
    """JAXSHARP_MARCH_XLA_OPT: unset, a march compiles like any program (no options); a level
    gives its compiler options, which change the speed of the program, not its result."""
    assert march_jit_kwargs({}) == {} and march_jit_kwargs({"JAXSHARP_MARCH_XLA_OPT": " "}) == {}
    assert march_jit_kwargs({"JAXSHARP_MARCH_XLA_OPT": "3"}) == {"compiler_options": {
        "xla_backend_optimization_level": 3, "xla_llvm_disable_expensive_passes": False}}
    assert march_jit_kwargs({"JAXSHARP_MARCH_XLA_OPT": "0"})["compiler_options"][
        "xla_llvm_disable_expensive_passes"]
    for bad in ("4", "fast", "-1"):
        with pytest.raises(ValueError, match="JAXSHARP_MARCH_XLA_OPT"):
            march_jit_kwargs({"JAXSHARP_MARCH_XLA_OPT": bad})

    def march(x):
        return jax.lax.scan(lambda c, _: (jnp.sin(c) @ c * 0.5, None), x, None, length=50)[0]

    x = jnp.linspace(0.1, 0.9, 9).reshape(3, 3)
    plain = eqx.filter_jit(march)(x)
    for level in ("0", "3"):
        kw = march_jit_kwargs({"JAXSHARP_MARCH_XLA_OPT": level})
        assert jnp.allclose(eqx.filter_jit(march, **kw)(x), plain, rtol=1e-13, atol=0)


_CHILD = """
import json, os
import jax, jax.numpy as jnp
import jaxsharp
x = jax.jit(lambda x: jnp.sin(x) @ x)(jnp.ones((3, 3)))
d = jax.config.jax_compilation_cache_dir
print(json.dumps({"flags": os.environ.get("XLA_FLAGS"), "sum": float(x.sum()),
                  "entries": sorted(f for f in os.listdir(d) if "lambda" in f)}))
"""


def _child(tmp_path, **env):
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("JAXSHARP_", "JAX_COMPILATION_CACHE", "XLA_FLAGS"))}
    clean |= {"JAX_PLATFORMS": "cpu", "JAXSHARP_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", _CHILD], env=clean | env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_flag_reaches_the_compiler_in_a_fresh_process(tmp_path):
    """With the flag, the same program gets another persistent-cache entry (JAX hashes
    ``XLA_FLAGS`` into the key) and the same result."""
    on = _child(tmp_path)
    assert on["flags"] == FLAG and len(on["entries"]) == 1
    off = _child(tmp_path, JAXSHARP_XLA_FLAGS="0")
    assert off["flags"] is None and off["sum"] == on["sum"]
    assert len(off["entries"]) == 2  # a second key: the flag changed what XLA was asked


def test_cheap_compile_for_the_demo():
    """prefer_cheap_compile: level 0 for every program, 3 for the marches, unless the user chose."""
    env = {"XLA_FLAGS": FLAG}
    assert prefer_cheap_compile(env)
    assert env == {"XLA_FLAGS": f"{FLAG} {CHEAP_FLAGS}", "JAXSHARP_MARCH_XLA_OPT": "3"}
    assert not prefer_cheap_compile(env) and env["XLA_FLAGS"].count(CHEAP_FLAGS) == 1
    own = {"XLA_FLAGS": "--xla_backend_optimization_level=2", "JAXSHARP_MARCH_XLA_OPT": "1"}
    assert not prefer_cheap_compile(own)
    assert own == {"XLA_FLAGS": "--xla_backend_optimization_level=2",
                   "JAXSHARP_MARCH_XLA_OPT": "1"}
    march = {"JAXSHARP_MARCH_XLA_OPT": "0"}
    assert prefer_cheap_compile(march) and march["JAXSHARP_MARCH_XLA_OPT"] == "0"
    off = {"JAXSHARP_XLA_FLAGS": "off"}
    assert not prefer_cheap_compile(off) and off == {"JAXSHARP_XLA_FLAGS": "off"}


_CHILD_IMPORT = """
import json, os
from jax._src import xla_bridge
import jaxsharp, jaxsharp.cli, jaxsharp.figures, jaxsharp.io
jaxsharp.cli.build_parser().parse_args(["demo"])
before = xla_bridge.backends_are_initialized()
from jaxsharp._xla import prefer_cheap_compile
added = prefer_cheap_compile()
import jax, jax.numpy as jnp
x = jax.jit(lambda x: jnp.sin(x) @ x)(jnp.ones((3, 3)))
print(json.dumps({"before": before, "added": added, "flags": os.environ.get("XLA_FLAGS"),
                  "march": os.environ.get("JAXSHARP_MARCH_XLA_OPT"), "sum": float(x.sum()),
                  "again": prefer_cheap_compile()}))
"""


def test_importing_jaxsharp_leaves_the_cpu_client_to_the_command(tmp_path):
    """Importing jaxsharp and reading the command line create no JAX array, so `jaxsharp demo`
    can still set XLA_FLAGS; once the client exists prefer_cheap_compile does nothing."""
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("JAXSHARP_", "JAX_COMPILATION_CACHE", "XLA_FLAGS"))}
    clean |= {"JAX_PLATFORMS": "cpu", "JAXSHARP_COMPILATION_CACHE": "0"}
    out = subprocess.run([sys.executable, "-c", _CHILD_IMPORT], env=clean, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert not r["before"] and r["added"] and not r["again"]
    assert r["flags"] == f"{FLAG} {CHEAP_FLAGS}" and r["march"] == "3"
    assert r["sum"] == pytest.approx(27 * float(jnp.sin(1.0)), rel=1e-14)
