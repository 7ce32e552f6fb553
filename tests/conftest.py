"""One BLAS thread per process, as every rtmba process runs (rtmba/__init__.py): set
before any test module imports numpy, so that the GP tests' solves do not contend with
the search threads for cores (131 s for those tests with threaded BLAS, 15 s without)."""

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
