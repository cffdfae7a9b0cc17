"""The projector's config (drake_afc.systems.projector.TaskNullSpaceProjector)."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
from dataclasses import dataclass

from drake_afc.validation import require_choice, require_non_negative


@dataclass
class ProjectorConfig:
    """The task/null-space decomposition shared by the controllers (drake_afc.math.decomposition)."""

    null_scaling: str = "mass"  # "mass" (Lambda_v = 1, docs/method.md) or "unit" (|Z| = 1)
    singular_threshold: float = 1e-3  # >= 0: manipulability below which the task inverse is damped
    max_damping: float = 1e-4  # >= 0: lambda^2 at zero manipulability

    def validate(self, path: str = "projector") -> None:
        require_choice(self.null_scaling, ("mass", "unit"), f"{path}.null_scaling")
        require_non_negative(self.singular_threshold, f"{path}.singular_threshold")
        require_non_negative(self.max_damping, f"{path}.max_damping")
