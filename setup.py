# Only here for cffi: it builds the C library's Python extension during `pip install`.
from setuptools import setup

setup(cffi_modules=["libs/rprop_c/build_ffi.py:ffibuilder"])
