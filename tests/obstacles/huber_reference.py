"""Reference numbers for the obstacle modulation, from Huber's own code.

Runs `obs_avoidance_interpolation_moving` of hubernikus/dynamic_obstacle_avoidance
(with hubernikus/various_tools for its direction space) on the ellipses and
points of `ncds-embedded/src/obstacle/tests.rs` (`HUBER`), static
obstacles with the tail effect (Huber's defaults), and prints them as Rust
rows. Moving obstacles are not compared: Huber's code keeps only the normal
part of an approaching obstacle's velocity, scaled by 1.3 and faded by
exp(1 − Γ), where ncds modulates the velocity relative to the obstacle
(`ẋ = G (f − ẋ_obs) + ẋ_obs`, faded by h). Not run in CI: it needs both repositories checked
out and numpy, scipy, shapely, matplotlib.

    python3 tests/obstacles/huber_reference.py DYNAMIC_OBSTACLE_AVOIDANCE_DIR VARIOUS_TOOLS_DIR
"""

import sys

import numpy as np

sys.path[:0] = sys.argv[1:3]
from dynamic_obstacle_avoidance.avoidance.modulation import obs_avoidance_interpolation_moving  # noqa: E402
from dynamic_obstacle_avoidance.obstacles import Ellipse  # noqa: E402

# centre, semi-axes, margin, yaw (rad), velocity
OBSTACLES = [
    ((1.0, -0.5), (2.0, 1.0), 0.25, 0.6, (0.0, 0.0)),
    ((-3.0, 2.0), (0.8, 0.8), 0.0, 0.0, (0.0, 0.0)),
]
# (obstacle indices, x, f)
CASES = [
    ((0,), (4.0, 1.0), (-1.0, -0.2)),
    ((0,), (-1.5, -2.0), (0.7, 0.9)),
    ((0,), (1.0, 1.4), (0.1, -1.0)),
    ((0, 1), (-1.0, 0.8), (1.0, 0.1)),
    ((0, 1), (-2.2, 3.3), (0.5, -1.0)),
    ((0, 1), (1.6, 1.2), (0.0, -1.0)),
]


def ellipse(center, semi_axes, margin, yaw, vel):
    # EllipseWithAxes takes full axes; ncds scales distance by the
    # geometric mean of the semi-axes with margin.
    with_margin = np.array(semi_axes) + margin
    return Ellipse(
        center_position=np.array(center),
        axes_length=2 * np.array(semi_axes),
        margin_absolut=margin,
        distance_scaling=1 / np.prod(with_margin) ** (1 / len(semi_axes)),
        orientation=yaw,
        linear_velocity=np.array(vel),
        tail_effect=True,
    )


for idx, x, f in CASES:
    obs = [ellipse(*OBSTACLES[i]) for i in idx]
    v = obs_avoidance_interpolation_moving(np.array(x), np.array(f), obs)
    print(f"    (&{list(idx)}, [{x[0]!r}, {x[1]!r}], [{f[0]!r}, {f[1]!r}], [{float(v[0])!r}, {float(v[1])!r}]),")
