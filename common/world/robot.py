"""Pioneer 3-DX parameters (design §2) and the quantities derived from them.

All lengths in m, masses in kg, inertias in kg·m², speeds in m/s and rad/s.
"""

from __future__ import annotations

import dataclasses
from math import hypot

from common.config import param, validate


@dataclasses.dataclass(frozen=True, slots=True)
class RobotParams:
    """Physical parameters of the differential-drive base (defaults: Pioneer 3-DX)."""

    wheel_radius: float = param(0.0975, 0.01, 1.0, doc="wheel radius r [m]")
    half_track: float = param(0.165, 0.05, 2.0, doc="half the wheel track b [m]")
    platform_mass: float = param(8.0, 0.1, 1000.0, doc="platform mass m_c [kg]")
    wheel_mass: float = param(0.5, 0.001, 100.0, doc="mass of one wheel m_w [kg]")
    platform_inertia: float = param(0.235, 1e-4, 1000.0, doc="platform yaw inertia I_c [kg m^2]")
    com_offset: float = param(-0.05, -1.0, 1.0, doc="mass-centre offset d ahead of the axle [m]")
    body_front: float = param(0.210, 0.0, 2.0, doc="body extent ahead of the axle [m]")
    body_rear: float = param(0.301, 0.0, 2.0, doc="body extent behind the axle [m]")
    body_width: float = param(0.425, 0.05, 2.0, doc="body width [m]")
    max_speed: float = param(1.0, 0.01, 10.0, doc="translational speed limit [m/s]")
    max_turn_rate: float = param(1.74, 0.01, 20.0, doc="rotational speed limit [rad/s]")
    accel: float = param(0.3, 0.01, 20.0, doc="translational acceleration limit [m/s^2]")
    decel: float = param(0.6, 0.01, 20.0, doc="translational deceleration limit [m/s^2]")
    turn_accel: float = param(1.74, 0.01, 50.0, doc="rotational acceleration limit [rad/s^2]")
    laser_offset: float = param(0.02, -1.0, 1.0, doc="laser mount ahead of the axle [m]")

    def __post_init__(self) -> None:
        validate(self, "robot.")

    @property
    def c(self) -> float:
        """c = r / (2b) [1]."""
        return self.wheel_radius / (2.0 * self.half_track)

    @property
    def total_mass(self) -> float:
        """m = m_c + 2 m_w [kg]."""
        return self.platform_mass + 2.0 * self.wheel_mass

    @property
    def wheel_spin_inertia(self) -> float:
        """I_w = ½ m_w r² [kg m²] (about the axle)."""
        return 0.5 * self.wheel_mass * self.wheel_radius**2

    @property
    def wheel_diam_inertia(self) -> float:
        """I_m = ¼ m_w r² [kg m²] (about a diameter)."""
        return 0.25 * self.wheel_mass * self.wheel_radius**2

    @property
    def yaw_inertia(self) -> float:
        """I = I_c + m_c d² + 2 m_w b² + 2 I_m, about the axle midpoint P0 [kg m²]."""
        return (
            self.platform_inertia
            + self.platform_mass * self.com_offset**2
            + 2.0 * self.wheel_mass * self.half_track**2
            + 2.0 * self.wheel_diam_inertia
        )

    @property
    def footprint(self) -> tuple[tuple[float, float], ...]:
        """Body box corners in the robot frame (x forward, y left) [m], counter-clockwise."""
        w = 0.5 * self.body_width
        return (
            (self.body_front, -w),
            (self.body_front, w),
            (-self.body_rear, w),
            (-self.body_rear, -w),
        )

    @property
    def bounding_radius(self) -> float:
        """Radius of the circle about P0 that holds the whole body [m]."""
        return max(hypot(x, y) for x, y in self.footprint)
