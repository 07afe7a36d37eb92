"""The paper's grasp maths: stability angles, velocity fields and the mode machine.

Pure numpy, no I/O. Arrays of contacts ``c`` and unit normals ``n`` have shape
(..., m, 3): m fingertips, any leading batch dimensions.
"""

from reflexviz.grasp.adjustment import (cfgd_field, cfgd_velocities, force_regulated_normal_speeds, pgd_field,
                                       pgd_velocities, with_normal_bias)
from reflexviz.grasp.closing import closing_field, closing_velocities
from reflexviz.grasp.modes import Phase, ReflexState, next_mode
from reflexviz.grasp.orientation import (
    angles_and_gradients_from_directions,
    orientation_field,
    orientation_velocities,
    sensing_angle_gradients,
    sensing_angles,
    sensing_angles_and_gradients,
)
from reflexviz.grasp.stability import (
    ANTIPODAL,
    AntipodalStability,
    StabilityFunction,
    stability_angles,
    stability_gradients,
    stability_value,
)

__all__ = [
    "ANTIPODAL",
    "angles_and_gradients_from_directions",
    "AntipodalStability",
    "Phase",
    "ReflexState",
    "StabilityFunction",
    "cfgd_field",
    "cfgd_velocities",
    "closing_field",
    "closing_velocities",
    "next_mode",
    "orientation_field",
    "orientation_velocities",
    "pgd_field",
    "pgd_velocities",
    "sensing_angle_gradients",
    "sensing_angles",
    "sensing_angles_and_gradients",
    "stability_angles",
    "stability_gradients",
    "stability_value",
    "with_normal_bias",
    "force_regulated_normal_speeds",
]
