"""Which processor the compiled kernels target (limbkin._target)."""
from limbkin._target import TUNING_MODEL, choose_numba_target

AVX512 = {"sse2", "avx", "avx2", "fma", "avx512f", "avx512dq"}
AVX2 = {"sse2", "avx", "avx2", "fma"}


def test_avx512_hosts_get_the_haswell_tuning_unless_the_user_chose():
    assert choose_numba_target({}, AVX512, "x86_64") == TUNING_MODEL
    assert choose_numba_target({}, AVX2, "x86_64") is None             # host code is AVX2 already
    assert choose_numba_target({}, AVX512, "aarch64") is None
    assert choose_numba_target({"LIMBKIN_NUMBA_CPU": "host"}, AVX512, "x86_64") is None
    assert choose_numba_target({"NUMBA_CPU_NAME": "generic"}, AVX512, "x86_64") is None
    assert choose_numba_target({"NUMBA_CPU_FEATURES": "+avx2"}, AVX512, "x86_64") is None


def test_the_choice_reaches_numba():
    import os

    from numba.core import config

    import limbkin  # noqa: F401  (applies the choice on import)

    assert config.CPU_NAME == (os.environ.get("NUMBA_CPU_NAME") or None)
    # only the model is named: numba keeps the host's features (AVX-512 stays enabled)
    assert config.CPU_FEATURES == (os.environ.get("NUMBA_CPU_FEATURES") or None)
