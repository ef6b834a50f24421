"""Build the planner's C kernel as a plain shared library (loaded with ctypes).

The kernel has no Python C-API entry point on purpose: the same `kernel.c` is compiled into
the native FMU (fmu/), so Python and the FMU run one implementation of the numerics.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "controller.planner._ebplan_kernel",
            sources=["controller/planner/kernel.c"],
            extra_compile_args=["-O3", "-std=c99", "-fno-fast-math"],
        )
    ]
)
