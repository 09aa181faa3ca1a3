"""Build hook for the optional C reward kernel; everything else is in pyproject.toml.

On x86-64 with a Unix compiler (GCC or clang), the kernel is tuned for the building CPU
(``-mtune=native``): tuning changes instruction scheduling only, never the instruction set,
so the result still runs on any x86-64 CPU (the kernel picks its AVX2 / AVX-512 variant at
load time). Measured on the dev machine: one forward pass 1.9 µs and a batch of 16 29 µs
with generic tuning; 0.6 µs and 8.4 µs tuned (the kernel's first, float64 version).
"""

import platform

from setuptools import setup
from setuptools.command.build_ext import build_ext


class TunedBuildExt(build_ext):
    def build_extensions(self):
        if self.compiler.compiler_type == "unix" and platform.machine().lower() in (
            "x86_64",
            "amd64",
        ):
            for ext in self.extensions:
                ext.extra_compile_args = [*ext.extra_compile_args, "-mtune=native"]
        super().build_extensions()


setup(cmdclass={"build_ext": TunedBuildExt})
