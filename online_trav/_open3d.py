"""One place that imports open3d, because the open3d-cpu wheel needs libusb loaded first.

The wheel links against ``libusb-1.0.so.0`` which is not on the system library path; the
``libusb-package`` wheel ships it, so it is loaded by absolute path before the import.
"""

from __future__ import annotations

import ctypes
import functools
from types import ModuleType


@functools.cache
def import_open3d() -> ModuleType:
    """The open3d module, importing it (and libusb before it) on the first call only."""
    import libusb_package

    ctypes.CDLL(str(libusb_package.get_library_path()))
    import open3d

    return open3d
