"""The simulated mechanism (core/plant.py) behind the hardware interface a vendor implements:
the template's hardware, and what ``pmech check-driver`` is tested against."""

from __future__ import annotations

from ..core import trajectory as traj
from ..core.params import Params
from ..core.plant import Plant, initial_state
from ..core.scalar import Model
from .hardware import DriveHardware, Encoders


class SimulatedDrives(DriveHardware):
    """A write integrates one period with those torques held (RK4, zero-order hold, as the
    plant node does); a read is what the (possibly imperfect, ``plant.*``) encoders report.
    It starts on the reference's first point, as the plant does: a real mechanism starts
    where it stands, and the job must start there (homing is the cell PLC's)."""

    def __init__(self, params: Params):
        ref0 = traj.reference(Model(params), traj.from_params(params), 0.0)
        x0, v0 = initial_state(params, ref0.x, ref0.x_dot)
        self.plant = Plant(params, x0, v0)
        self.dt = params.dt
        self.last: Encoders | None = None

    def read(self) -> Encoders:
        try:
            js = self.plant.measure()
        except (ZeroDivisionError, ValueError):
            # the model's joint rates are undefined exactly at a singular pose (a mechanism
            # left to coast can stop on one); real encoders read on: the last reading
            if self.last is None:
                raise
            return self.last
        self.last = Encoders(js.q, js.q_dot, js.phi, js.phi_dot)
        return self.last

    def write(self, torques: tuple[float, float, float, float]) -> None:
        self.plant.step(torques[:2], torques[2:], self.dt)

    def disable(self) -> None:
        """Torque-free: the mechanism coasts on (a write of zeros each period)."""

    def point(self) -> tuple[float, float]:
        """The true output point (a simulation knows it; a real driver does not)."""
        x = self.plant.sample().x
        return float(x[0]), float(x[1])
