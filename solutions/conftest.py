"""Solution notebook test set-up (the same as tests/conftest.py: nbval collects solutions/ on its own).

MANIPULATION_SHORT=1 is the one switch that makes notebook loops run short; the notebook kernels
that nbval starts inherit it from this process. Single-threaded BLAS keeps the two pytest
workers from fighting over the two cores.
"""

import os

os.environ.setdefault("MANIPULATION_SHORT", "1")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
