"""descloc: 6-DOF camera localization in dense point clouds by direct 2D-3D descriptor matching."""

import os

# OpenMP threads that have finished a parallel region sleep instead of spinning (GNU OpenMP
# spins for a while by default). Several OpenMP runtimes take turns in one process here (the
# Numba forest kernel, faiss, COLMAP's SIFT and mapping, scikit-learn), and on a machine with
# few cores the spinning threads of one take the CPU from the next: on 2 cores a query's
# Descriptor-Matcher time went from 1.57 s to 0.88 s (docs/performance.md). It must be set
# before the first OpenMP runtime loads, hence here; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# The system zlib (libz.so.1, which Pillow and OpenCV link) must be in the process before
# pycolmap: pycolmap's extension carries its own zlib (zlib-ng) and exports its symbols, and a
# libz.so.1 loaded after it has part of its calls bound to that copy, so the next PNG that
# Pillow or OpenCV encodes aborts the process (``free(): invalid pointer`` in deflateEnd).
# Every entry point imports this package before anything of its own, hence here; both are
# cheap (about 5 ms). tests/test_package.py runs the failing order.
import zlib  # noqa: E402, F401  (Python's own zlib module: links libz.so.1 where it is shared)

from PIL import _imaging  # noqa: E402, F401  (Pillow's C core: links the libz.so.1 it encodes with)

__version__ = "0.1.0"
