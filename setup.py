"""Build configuration beyond pyproject.toml: the planner's optional C accelerator.

The extension is optional (setuptools' ``optional=True``): when it does not compile, the install goes
on without it and the planner uses its pure-Python backend (see planner/backend.py).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "planner._accel",
            ["planner/_accel.c"],
            optional=True,
            extra_compile_args=["-O2"],
        )
    ]
)
