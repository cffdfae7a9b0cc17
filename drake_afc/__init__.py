"""drake_afc: adaptive fuzzy force control of a redundant arm, as a Drake block diagram."""

__version__ = "0.1.0"

import logging as _logging


class _HalfSpaceDeformableNotice(_logging.Filter):
    """Drops Drake's notice that rigid half-spaces take no part in deformable contact (there is none here)."""

    def filter(self, record):
        return "half spaces are not currently supported for deformable" not in record.getMessage()


_logging.getLogger("drake").addFilter(_HalfSpaceDeformableNotice())
