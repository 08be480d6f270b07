"""Point the ros-jazzy message wheels' CMake exports at this venv's Python and numpy headers.

The wheels are built on a manylinux image, and each `<pkg>__rosidl_generator_pyExport.cmake`
names that machine's include folders (/opt/python/cp3XX-cp3XX/...). A package that generates
Python bindings against those messages (pulsatile_pump_interfaces) then fails to configure.
This rewrites the include list of every such target to the running interpreter's Python and
numpy include folders. Idempotent: a file that already names them is left as it is.

    python tools/fix_wheel_cmake.py [PREFIX]     # PREFIX = the venv (default: sys.prefix)
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

INCLUDE_LINE = re.compile(r'(INTERFACE_INCLUDE_DIRECTORIES ")([^"]*)(")')


def python_includes() -> str:
    """This interpreter's C headers and numpy's, as a CMake list."""
    import numpy

    headers = (Path(sysconfig.get_paths()["include"]), Path(numpy.get_include()))
    return ";".join(str(path.resolve()) for path in headers)  # real paths: a symlinked venv too


def fix_file(path: Path, includes: str) -> bool:
    """Rewrite the Python/numpy include list of one export file; True when it changed."""
    text = path.read_text()

    def replace(match: re.Match[str]) -> str:
        entries = match.group(2).split(";")
        if not any("numpy" in e or "/include/python3" in e for e in entries):
            return match.group(0)  # another target's includes: not ours to touch
        return match.group(1) + includes + match.group(3)

    fixed = INCLUDE_LINE.sub(replace, text)
    if fixed == text:
        return False
    path.write_text(fixed)
    return True


def main(argv: list[str]) -> int:
    prefix = Path(argv[1]) if len(argv) > 1 else Path(sys.prefix)
    header = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not header.exists():
        print(f"fix_wheel_cmake: {header} is missing: install this Python's headers "
              f"(Debian: apt-get install python3-dev)", file=sys.stderr)
        return 1
    includes = python_includes()
    changed = [
        path
        for path in sorted((prefix / "share").glob("*/cmake/*__rosidl_generator_pyExport.cmake"))
        if fix_file(path, includes)
    ]
    print(f"fix_wheel_cmake: {len(changed)} export file(s) pointed at {includes}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
