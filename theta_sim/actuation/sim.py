"""SimHand: the MuJoCo twin behind the actuator interface. Horn angles become cable pulls on the tendon actuators."""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from pathlib import Path

import numpy as np

from theta_sim.actuation.calibration import Calibration
from theta_sim.actuation.hand import Hand
from theta_sim.errors import CommandError
from theta_sim.joints import JOINT_NAMES, SIDEWAYS_JOINT_NAMES, flexion_rad_to_interior_deg
from theta_sim.twin.dimensions import SERVO_NAMES
from theta_sim.twin.model import SCENE_XML, import_mujoco, load_model


class SimHand(Hand):
    """The digital twin. ``send()`` sets the servo targets; ``step()`` / ``settle()`` advance simulated time."""

    backend = "sim"
    default_device_id = "sim"
    clock = "simulated"

    @dataclass(frozen=True)
    class Config:
        scene: Path = SCENE_XML  # any MJCF that includes dexhand_right.xml
        slew_deg_per_s: float | None = None  # largest horn speed, per servo, in simulated time; None: unlimited

    def __init__(self, config: Config | None = None, calibration: Calibration | None = None) -> None:
        config = config or self.Config()
        super().__init__(calibration, slew_deg_per_s=config.slew_deg_per_s)
        self.config = config
        self.model = None
        self.data = None

    def _connect(self) -> None:
        mujoco = import_mujoco()
        self.model = load_model(Path(self.config.scene))
        self.data = mujoco.MjData(self.model)
        self._actuators = np.array([self.model.actuator(name).id for name in SERVO_NAMES])
        self._qpos = np.array([self.model.jnt_qposadr[self.model.joint(name).id] for name in JOINT_NAMES])
        self._sideways_qpos = np.array(
            [self.model.jnt_qposadr[self.model.joint(name).id] for name in SIDEWAYS_JOINT_NAMES])
        mujoco.mj_forward(self.model, self.data)

    def _disconnect(self) -> None:
        self.model = self.data = None

    def _write_servos(self, horn_deg: np.ndarray) -> None:
        self.data.ctrl[self._actuators] = self.servo_map.cable_pulls(horn_deg)

    def step(self, seconds: float) -> None:
        """Advance the physics by at least ``seconds`` of simulated time (whole steps of the model's timestep)."""
        self._require_connected()
        if isinstance(seconds, bool) or not isinstance(seconds, Real) or not np.isfinite(seconds) or seconds < 0:
            raise CommandError(f"simulated time must be a finite number >= 0, got {seconds!r}")
        steps = math.ceil(seconds / self.model.opt.timestep - 1e-9)  # 1e-9: 1.0 s is 500 steps, not 501
        if steps:
            import_mujoco().mj_step(self.model, self.data, nstep=steps)

    settle = step  # the name callers use when they wait for a pose to be reached

    def reset(self) -> None:
        """Back to the straight hand at rest, servo targets slack, time zero."""
        mujoco = import_mujoco()
        self._require_connected()
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._slew_from = None  # time went back to zero; the slack pose has no command to slew from

    def read(self) -> np.ndarray:
        """Measured interior angles of the 15 joints, in JOINT_NAMES order."""
        self._require_connected()
        return flexion_rad_to_interior_deg(self.data.qpos[self._qpos])

    def read_sideways_deg(self) -> np.ndarray:
        """Angles (deg) of the hinges the knuckle pairs move differentially, SIDEWAYS_JOINT_NAMES order: the thumb's
        roll from its mid-range rest, then the fingers' abduction (+ towards the pinky)."""
        self._require_connected()
        return np.rad2deg(self.data.qpos[self._sideways_qpos])

    @property
    def time(self) -> float:
        return float(self.data.time) if self.data is not None else 0.0

    def simulation(self):
        return (self.model, self.data) if self.data is not None else None
