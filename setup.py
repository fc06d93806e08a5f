"""Build of the compiled per-cycle kernels (everything else is in pyproject.toml).

Four CPython extension modules, each owned by its package. ``hardware._precise_sleep``
(``hardware/precise_sleep.c``, plain C, no headers beyond Python's) is the loop pacer's sleep: it reports when
the kernel woke the thread apart from when it had the interpreter lock back (``hardware.loop_pacer``).
``hardware._lbr_wire`` (``hardware/lbr_wire.c``, plain C too) decodes the arm's state and encodes its command in
the common case, leaving every other input to ``hardware.lbr_codec``'s Python code. The two
kernels, with no C++ in common (the supervisor uses
nothing of the executor's; the executor's kernel is described through ``safety.tool_kinematics.chain_description``
and, like the supervisor's, checked against its own Pinocchio model before use):

* ``runtime.executor._rate_kernel`` (``runtime/executor/rate_kernel.cpp``): the resolved-rate step and the
  joint acceleration governor on Pinocchio's C++ templates;
* ``safety._check_kernel`` (``safety/check_kernel.cpp``): the supervisor's tool kinematics and its fused
  no-violation pass.

They include Pinocchio's headers from the ``pin`` wheel (its cmeel prefix, with Boost) and Eigen's from
``cmeel-eigen``, both in ``[build-system] requires``; header-only use: no Pinocchio library is linked.

The kernels are optional: a machine without a C++17 compiler (or the headers) still installs, with a build
warning, and the Python code then runs its own reference implementation of the same law, slower, and says
so in a log warning (``Drive.native_refused``, ``ToolKinematics.native``). Speed, not safety, depends on
them: every check the kernels make, the Python path makes too. The tests require the kernels
(``tests/test_executor_rate_kernel.py``, ``tests/test_safety_check_kernel.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools import Extension, setup


def _cmeel_include() -> list[str]:
    """The cmeel prefix's include dirs (Pinocchio, Boost; Eigen under ``eigen3``), found on ``sys.path``;
    none (with a warning: the optional kernels then fail to compile and are skipped) when absent."""
    for entry in sys.path:
        inc = Path(entry) / "cmeel.prefix" / "include"
        if (inc / "pinocchio").is_dir() and (inc / "eigen3" / "Eigen").is_dir():
            return [str(inc), str(inc / "eigen3")]
    print(
        "warning: the compiled kernels need Pinocchio's and Eigen's headers (the 'pin' and 'cmeel-eigen' "
        f"wheels: <site-packages>/cmeel.prefix/include/{{pinocchio,eigen3}}); not found on sys.path={sys.path}",
        file=sys.stderr,
    )
    return []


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
        optional=True,  # a failed build leaves the Python path (see the module docstring)
    )


setup(
    ext_modules=[
        Extension(
            "hardware._precise_sleep",
            ["hardware/precise_sleep.c"],
            extra_compile_args=["-O2", "-std=c11", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Werror"],
            extra_link_args=["-s"],
            optional=True,  # without it the pacer sleeps with time.sleep and reports no GIL wait (NaN)
        ),
        Extension(
            "hardware._lbr_wire",
            ["hardware/lbr_wire.c"],
            # no fused multiply-add: the stamp is computed with the same IEEE operations as the Python path
            extra_compile_args=["-O2", "-std=c11", "-ffp-contract=off", "-Wall", "-Werror"],
            extra_link_args=["-s"],
            optional=True,  # without it lbr_codec's Python code does all of the decoding and encoding
        ),
        _kernel("runtime.executor._rate_kernel", "runtime/executor/rate_kernel.cpp"),
        _kernel("safety._check_kernel", "safety/check_kernel.cpp"),
    ]
)
