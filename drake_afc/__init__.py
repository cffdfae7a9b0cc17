"""drake_afc: adaptive fuzzy force control of a redundant arm, as a Drake block diagram."""

__version__ = "0.1.0"

import os as _os

# The controllers' linear algebra is on 6x6/7x7 matrices: multithreaded BLAS only adds overhead there, and
# on a loaded 2-core machine OpenBLAS's spinning threads made a 3 s closed-loop run take 4-28 s instead of
# 2.9 s (measured). Effective when drake_afc is imported before numpy; simulate() also limits the pools.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_name, "1")

import logging as _logging


class _HalfSpaceDeformableNotice(_logging.Filter):
    """Drops Drake's notice that rigid half-spaces take no part in deformable contact (there is none here)."""

    def filter(self, record):
        return "half spaces are not currently supported for deformable" not in record.getMessage()


_logging.getLogger("drake").addFilter(_HalfSpaceDeformableNotice())
