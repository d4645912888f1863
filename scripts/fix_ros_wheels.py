#!/usr/bin/env python3
"""Rewrite the build-machine include paths baked into the ROS 2 PyPI wheels.

The ros-* wheels' ``share/*/cmake/export_*__rosidl_generator_pyExport.cmake`` files name the
wheel builder's Python and NumPy include directories (``/opt/python/cp3NN-cp3NN/...``); building
any rosidl interface package against them fails with "includes non-existent path". This points
them at this interpreter's include dir and this NumPy's include dir. Idempotent; exits 1 if any
``/opt/python`` reference survives.

Usage: python fix_ros_wheels.py VENV   (run with the venv's own python)
"""
import re
import sys
import sysconfig
from pathlib import Path

import numpy


def main(venv: str) -> int:
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    if not Path(py_include, "Python.h").exists():
        print(f"fix_ros_wheels: {py_include}/Python.h missing (install python3.11-dev)", file=sys.stderr)
        return 1
    files = sorted(Path(venv, "share").glob("*/cmake/export_*__rosidl_generator_pyExport.cmake"))
    numpy_dir = re.compile(r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/_core/include")
    python_dir = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
    changed = 0
    for path in files:
        text = path.read_text()
        fixed = python_dir.sub(py_include, numpy_dir.sub(np_include, text))
        if fixed != text:
            path.write_text(fixed)
            changed += 1
    left = [str(p) for p in files if "/opt/python" in p.read_text()]
    if left:
        print("fix_ros_wheels: /opt/python still referenced in:\n  " + "\n  ".join(left), file=sys.stderr)
        return 1
    print(f"fix_ros_wheels: {changed} of {len(files)} export files rewritten", file=sys.stderr)
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1]))
