"""Build of the optional compiled vehicle steps (``flexfollow._native``).

Everything else is configured in pyproject.toml. The extension is optional: where
no C compiler is found the package installs without it and steps every model in
Python (the same numbers, slower; ``flexfollow.compiled.ENABLED`` and ``STATUS`` say
which, as does ``flexfollow --version``).
Floating-point contraction (fused multiply-add) is turned off and the C library's
functions are called as CPython calls them, so that each compiled step rounds exactly
as the Python step does (src/flexfollow/_native.c; a compiler that cannot promise
strict double arithmetic fails the build, and the package steps in Python).
"""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# No fused multiply-add, and the C library's own sin, cos, pow, atan2 and fmod called as
# CPython's math module calls them (not fused into sincos, not folded, not intrinsics).
UNIX_FLAGS = [
    "-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos",
    "-fno-builtin-sincos", "-fno-builtin-pow", "-fno-builtin-atan2", "-fno-builtin-fmod",
    "-fno-builtin-hypot", "-fno-builtin-exp",
]  # fmt: skip
MSVC_FLAGS = ["/O2", "/fp:strict"]


class BuildExt(build_ext):
    """Adds the compiler's flags for IEEE-exact arithmetic."""

    def build_extensions(self) -> None:
        flags = MSVC_FLAGS if self.compiler.compiler_type == "msvc" else UNIX_FLAGS
        for ext in self.extensions:
            ext.extra_compile_args = [*ext.extra_compile_args, *flags]
        super().build_extensions()


setup(
    ext_modules=[
        Extension("flexfollow._native", ["src/flexfollow/_native.c"], optional=True),
    ],
    cmdclass={"build_ext": BuildExt},
)
