"""Safe, comfortable options (paper Table 1) and the four hierarchies that use them."""

from optdrive.options.core import (
    LATERAL,
    LONGITUDINAL,
    N_OPTIONS,
    OPTION_NAMES,
    OptionParams,
    status,
    targets,
)

__all__ = [
    "LATERAL",
    "LONGITUDINAL",
    "N_OPTIONS",
    "OPTION_NAMES",
    "OptionParams",
    "status",
    "targets",
]
