"""The ``isac`` command line.

Every process of the group works on small matrices (6 joints, a few hundred samples), where a threaded BLAS
only fights over the cores: measured, learning both models from a demonstration takes 41 ms single-threaded
and 125 ms with OpenBLAS's default threads on 2 cores. So the CLI, and the agents it spawns, default to one
thread; set the variables yourself to override.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
