"""Build of corral's C extension modules (the rest of the metadata is in pyproject.toml).

The compiled kernels (``corral.geometry._smalllp``, ``corral.cspace._fastsub``) are built by
``pip install -e .`` / ``pip install .``; after editing a ``.c``/``.h`` file, run
``pip install -e .`` again to rebuild them.
"""

import numpy as np
from setuptools import Extension, setup

#: IEEE semantics exactly: no fast-math, no FMA contraction (a fused multiply-add rounds once
#: and would change the kernels' answers bit for bit across machines).
CFLAGS = ["-O2", "-std=c11", "-fno-fast-math", "-ffp-contract=off", "-fno-strict-aliasing",
          "-Wall", "-Wextra", "-Wno-unused-function", "-Wno-missing-field-initializers"]
HEADERS = ["src/corral/geometry/smalllp_core.h", "src/corral/geometry/ck_check.h"]


def _ext(name: str, source: str) -> Extension:
    return Extension(name, [source], include_dirs=[np.get_include()], depends=HEADERS,
                     extra_compile_args=CFLAGS,
                     define_macros=[("NPY_TARGET_VERSION", "NPY_1_25_API_VERSION")])


setup(ext_modules=[
    _ext("corral.geometry._smalllp", "src/corral/geometry/_smalllp.c"),
    _ext("corral.cspace._fastsub", "src/corral/cspace/_fastsub.c"),
])
