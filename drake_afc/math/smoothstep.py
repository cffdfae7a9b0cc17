"""The C1 smoothstep shared by the activation ramps (drake_afc.math.adaptive_law.activation_ramp) and the
singular-region blend."""


def smoothstep(x: float) -> float:
    """3 x^2 - 2 x^3 for x in [0, 1] (0 and 1 at the ends, zero slope there)."""
    return x * x * (3.0 - 2.0 * x)


def smoothstep_slope(x: float) -> float:
    """d/dx of :func:`smoothstep`: 6 x (1 - x)."""
    return 6.0 * x * (1.0 - x)


def singular_blend(manipulability: float, enter: float, leave: float) -> float:
    """beta in [0, 1]: 1 at or below ``enter``, 0 at or above ``leave``, a C1 smoothstep in between
    (manipulability dimensionless here: the product of J's singular values, m^3 rad^3 for task rows [v; w])."""
    if manipulability <= enter:
        return 1.0
    if manipulability >= leave:
        return 0.0
    return smoothstep((leave - manipulability) / (leave - enter))
