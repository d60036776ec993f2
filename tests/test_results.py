"""One enumeration of solver result codes: every module's names are aliases of it, and each code
has a message; an unknown code is a clear error."""

import jax.numpy as jnp
import pytest

from jaxsharp import beam, coupled, results


def test_every_namespace_aliases_the_one_enumeration():
    assert (beam.STATIC_SUCCESS, beam.RESULT_SUCCESS,
            coupled.NEWTON_SUCCESS) == (results.SUCCESS,) * 3
    assert (beam.STATIC_MAX_STEPS_REACHED, beam.RESULT_MAX_STEPS,
            coupled.NEWTON_MAX_STEPS_REACHED) == (results.MAX_STEPS_REACHED,) * 3
    assert (beam.STATIC_NONFINITE, beam.RESULT_NONFINITE,
            coupled.NEWTON_NONFINITE) == (results.NONFINITE,) * 3
    assert coupled.TRIM_IMPLAUSIBLE == results.IMPLAUSIBLE
    codes = [results.SUCCESS, results.MAX_STEPS_REACHED, results.NONFINITE, results.IMPLAUSIBLE]
    assert len(set(codes)) == len(codes) and set(codes) == set(results.MESSAGES)


def test_message_of_a_code_and_of_an_array():
    assert results.message(results.SUCCESS) == "converged"
    assert "non-finite" in results.message(jnp.asarray(results.NONFINITE, jnp.int32))
    with pytest.raises(ValueError, match="unknown result code 7"):
        results.message(7)
