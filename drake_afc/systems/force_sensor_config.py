"""The force sensor's config (drake_afc.systems.force_sensor.ForceSensor)."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.
from dataclasses import dataclass, field

from drake_afc.validation import (
    require,
    require_finite_vector,
    require_non_negative,
    require_range,
    shown,
)


@dataclass
class ForceSensorConfig:
    """The wrench sensor at the tool tip: contact results plus optional seeded Gaussian noise and bias."""

    noise_std: float = 0.0  # >= 0: standard deviation of each force component (N); moments get noise_std * 0.01 m
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)  # constant [force (N); moment (N m)], 6 in +-1e4
    seed: int = 0  # >= 0
    sample_period: float = 1e-3  # s, in [1e-5, 1]: the noise is redrawn every sample_period, held in between

    def validate(self, path: str = "force_sensor") -> None:
        require_non_negative(self.noise_std, f"{path}.noise_std", "N")
        require_finite_vector(self.bias, 6, f"{path}.bias", 1e4)
        require(isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0, f"{path}.seed",
                f"must be an integer >= 0, got {shown(self.seed)}")
        # Bounded below: the simulator stops at every sample (1e-300 s would never end).
        require_range(self.sample_period, f"{path}.sample_period", 1e-5, 1.0, unit="s")
