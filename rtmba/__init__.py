"""rtmba: real-time model-based reinforcement learning over Eclipse Zenoh.

Every rtmba process (``python -m rtmba ...``, the services it spawns) starts here, before
numpy is imported: the linear algebra runs on one thread per process unless the user set
otherwise. A run is several processes on a few cores; a multithreaded BLAS in each of them
oversubscribes the cores (the Gaussian processes' solves ran 3x slower for it, measured).
"""

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
