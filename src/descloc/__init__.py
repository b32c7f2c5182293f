"""descloc: 6-DOF camera localization in dense point clouds by direct 2D-3D descriptor matching."""

import os

# OpenMP threads that have finished a parallel region sleep instead of spinning (GNU OpenMP
# spins for a while by default). Several OpenMP runtimes take turns in one process here (the
# Numba forest kernel, faiss, COLMAP's SIFT and mapping, scikit-learn), and on a machine with
# few cores the spinning threads of one take the CPU from the next: on 2 cores a query's
# Descriptor-Matcher time went from 1.57 s to 0.88 s (docs/performance.md). It must be set
# before the first OpenMP runtime loads, hence here; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
