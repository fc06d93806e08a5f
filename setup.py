"""Build of the compiled per-cycle kernels (everything else is in pyproject.toml).

Two CPython extension modules, each owned by its package and independent of the other (the safety
supervisor shares no code with the executor, in C++ as in Python):

* ``runtime.executor._rate_kernel`` (``runtime/executor/rate_kernel.cpp``): the resolved-rate step and the
  joint acceleration governor on Pinocchio's C++ templates;
* ``safety._check_kernel`` (``safety/check_kernel.cpp``): the supervisor's tool kinematics and its fused
  no-violation pass.

They include Pinocchio's headers from the ``pin`` wheel (its cmeel prefix, with Boost) and Eigen's from
``cmeel-eigen``, both in ``[build-system] requires``; header-only use: no Pinocchio library is linked. The
Python code falls back to its own (reference) implementation when a kernel is absent and says so; the tests
require the kernels (``tests/test_executor_rate_kernel.py``, ``tests/test_safety_check_kernel.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools import Extension, setup


def _cmeel_include() -> list[str]:
    """The cmeel prefix's include dirs (Pinocchio, Boost; Eigen under ``eigen3``), found on ``sys.path``."""
    for entry in sys.path:
        inc = Path(entry) / "cmeel.prefix" / "include"
        if (inc / "pinocchio").is_dir() and (inc / "eigen3" / "Eigen").is_dir():
            return [str(inc), str(inc / "eigen3")]
    raise RuntimeError(
        "building the kernels needs Pinocchio's and Eigen's headers (the 'pin' and 'cmeel-eigen' wheels: "
        f"<site-packages>/cmeel.prefix/include/{{pinocchio,eigen3}}); not found on sys.path={sys.path}"
    )


_ARGS = [
    "-std=c++17",
    "-O2",
    "-DNDEBUG",
    "-ffp-contract=off",  # no fused multiply-add: the same IEEE operations as the Python reference
    "-fvisibility=hidden",
    "-g0",  # no debug info: Pinocchio's templates make it ~60 MB per module
    "-Wno-deprecated-declarations",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
]


def _kernel(name: str, source: str) -> Extension:
    return Extension(
        name,
        [source],
        include_dirs=_cmeel_include(),
        extra_compile_args=_ARGS,
        extra_link_args=["-s"],  # stripped
        language="c++",
    )


setup(
    ext_modules=[
        _kernel("runtime.executor._rate_kernel", "runtime/executor/rate_kernel.cpp"),
        _kernel("safety._check_kernel", "safety/check_kernel.cpp"),
    ]
)
