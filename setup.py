"""Build configuration beyond pyproject.toml: the planner's optional C accelerator.

The extension is optional (setuptools' ``optional=True``): when it does not compile, the install goes
on without it and the planner uses its pure-Python path (see services/frigg_autonomy/planner/accel.py).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "services.frigg_autonomy.planner._accel",
            ["services/frigg_autonomy/planner/_accel.c"],
            optional=True,
            extra_compile_args=["-O2"],
        )
    ]
)
