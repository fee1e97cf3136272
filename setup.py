"""Build hook for the one compiled module, protocol._fast (everything else is in
pyproject.toml). The extension is optional: where no C compiler is found the install
goes on and protocol.decision runs its pure-Python reference of the same searches."""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "protocol/_fast.c"
# The module carries its source's hash (protocol._fast.SOURCE_SHA256), so that a build
# older than the source is caught (tests/unit/test_fast.py) instead of silently run.
DIGEST = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "protocol._fast",
            [SOURCE],
            define_macros=[("ZFLEET_FAST_SOURCE_SHA256", f'"{DIGEST}"')],
            # The compiled searches must give Python's results bit for bit: no fused
            # multiply-adds (aarch64 contracts by default), and sin and cos called as
            # Python's math module calls them (GCC would fuse a pair into sincos, which
            # a libm need not round the same; pow(x, 2.0) called, as Python's x ** 2 calls
            # it, not folded into x * x)
            # (and no x87 excess precision, where a 32-bit build would use it)
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math",
                                "-fexcess-precision=standard", "-fno-builtin-sin",
                                "-fno-builtin-cos", "-fno-builtin-pow"],
            optional=True,
        )
    ]
)
