"""Build hook for the one compiled module, protocol._fast (everything else is in
pyproject.toml). The extension is optional: where no C compiler is found the install
goes on and protocol.decision runs its pure-Python reference of the same searches."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "protocol._fast",
            ["protocol/_fast.c"],
            # no fused multiply-adds (aarch64 contracts by default): the compiled searches
            # must give Python's results bit for bit
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
            optional=True,
        )
    ]
)
