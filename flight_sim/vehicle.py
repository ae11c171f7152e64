"""One JSBSim F450 quadcopter: owns the ``FGFDMExec``, reads state, writes motor commands.

Rates: the control tick is ``CONTROL_HZ`` (120 Hz). In the air each tick is one 1/120 s physics
step; within ``GROUND_ZONE_M`` of the ground it is two 1/240 s steps, because the model's ground
contact chatters at 120 Hz and settles at 240 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from flight_sim import properties as props
from flight_sim.autopilot import VehicleState
from flight_sim.geodesy import LocalFrame

# flight_sim's own copy of JSBSim's F450 without the parts it never uses (sensor systems, the
# disengaged SCAS and mixer; flight_sim/aircraft/F450_lean/F450_lean.xml says why it flies the
# same to the bit): about a third less work per physics step.
MODEL_NAME = "F450_lean"
AIRCRAFT_DIR = Path(__file__).resolve().parent / "aircraft"
# JSBSim's own F450 (from the jsbsim package), kept for the side-by-side test of the two.
STOCK_MODEL_NAME = "F450"
CONTROL_HZ = 120
CONTROL_DT_S = 1.0 / CONTROL_HZ
GROUND_SUBSTEPS = 2
GROUND_ZONE_M = 2.0
# Height of the centre of gravity above the ground at rest (the model's contact points).
CG_HEIGHT_M = 0.1524
ON_GROUND_MARGIN_M = 0.03
# Propellers are spun up for this long with the state frozen before an airborne start.
SPIN_UP_S = 1.0
SPIN_UP_THROTTLE = 0.414
M_PER_FT = props.M_PER_FT


class VehicleFaultError(RuntimeError):
    """The physics state stopped being finite (JSBSim keeps running on NaN, so we check)."""


class _SilentLogger(jsbsim.FGLogger):
    """Drops JSBSim's log records ("INCOMPATIBLE CFG FILE", "Failed to tie property", ...)."""

    def set_level(self, level: object) -> None:
        pass

    def file_location(self, filename: str, line: int) -> None:
        pass

    def message(self, message: str) -> None:
        pass

    def format(self, format: object) -> None:
        pass

    def flush(self) -> None:
        pass


_LOGGER = _SilentLogger()


def silence_jsbsim() -> None:
    """Install the silent logger for this thread (JSBSim keeps loggers per thread)."""
    jsbsim.set_logger(_LOGGER)


@dataclass(slots=True)
class Wind:
    """Steady wind (towards which it blows, NED m/s) and optional MIL-spec turbulence."""

    north_mps: float = 0.0
    east_mps: float = 0.0
    turbulence_severity: int = 0  # 0 off, 1..7 MIL-spec severity
    turbulence_wind_at_20ft_mps: float = 0.0


@dataclass(slots=True)
class Geodetic:
    lat_deg: float
    lon_deg: float
    alt_m: float


class Vehicle:
    """A simulated F450. ``home`` is the ground point it starts on (AMSL metres)."""

    def __init__(
        self,
        home: Geodetic,
        *,
        yaw_deg: float = 0.0,
        airborne_alt_m: float | None = None,
        wind: Wind | None = None,
        seed: int = 1,
        model: str = MODEL_NAME,
    ) -> None:
        silence_jsbsim()
        self.home = home
        # The local frame's origin sits at the CG rest height, so down_m is 0 when landed.
        self.frame = LocalFrame(home.lat_deg, home.lon_deg, home.alt_m + CG_HEIGHT_M)
        # the root is jsbsim's own package folder (aircraft/, engine/, systems/); JSBSim's default
        # guess looks only in the environment's site-packages and fails when jsbsim is elsewhere.
        # The lean model's folder replaces aircraft/; engines and systems stay jsbsim's.
        fdm = jsbsim.FGFDMExec(str(Path(jsbsim.__file__).resolve().parent))
        fdm.set_debug_level(0)
        if model != STOCK_MODEL_NAME:
            fdm.set_aircraft_path(str(AIRCRAFT_DIR))
        if not fdm.load_model(model):
            raise RuntimeError(f"JSBSim could not load model {model!r}")
        self.fdm = fdm
        fdm[props.IC_LAT_GEOD_DEG] = home.lat_deg
        fdm[props.IC_LON_GC_DEG] = home.lon_deg
        fdm[props.IC_TERRAIN_ELEVATION_FT] = home.alt_m * props.FT_PER_M
        height_m = CG_HEIGHT_M + (airborne_alt_m or 0.0) + 0.003
        fdm[props.IC_H_AGL_FT] = height_m * props.FT_PER_M
        fdm[props.IC_PSI_TRUE_DEG] = yaw_deg
        fdm[props.RANDOM_SEED] = seed
        fdm.set_dt(CONTROL_DT_S / GROUND_SUBSTEPS)
        self._dt_near_ground = True
        if not fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        self.set_wind(wind or Wind())
        self._bind_nodes()
        self.sim_time_s = 0.0
        self.airborne_start = airborne_alt_m is not None and airborne_alt_m > 0.0
        if self.airborne_start:
            self._spin_up()
        self._motors = (0.0, 0.0, 0.0, 0.0)
        self.state = VehicleState()
        self.lat_deg = home.lat_deg
        self.lon_deg = home.lon_deg
        self.alt_m = home.alt_m
        self.height_agl_m = 0.0
        self.read_state()

    def _bind_nodes(self) -> None:
        """Look the per-tick properties up once: a cached ``FGPropertyNode`` reads and writes in
        ~0.03 us, ``fdm[name]`` parses the path every time (~0.45 us per write)."""
        pm = self.fdm.get_property_manager()

        def node(name: str) -> jsbsim.FGPropertyNode:
            found = pm.get_node(name, False)
            if found is None:
                raise RuntimeError(f"JSBSim property {name!r} not found")
            return found

        self._set_motor = tuple(
            node(name).set_double_value
            for name in (
                props.MOTOR_FR_EXT_ND,
                props.MOTOR_AL_EXT_ND,
                props.MOTOR_FL_EXT_ND,
                props.MOTOR_AR_EXT_ND,
            )
        )
        # Bound getters in the order read_state() unpacks them.
        self._getters = tuple(
            node(name).get_double_value
            for name in (
                props.LAT_GEOD_DEG,
                props.LON_DEG,
                props.H_SL_FT,
                props.H_AGL_FT,
                props.V_NORTH_FPS,
                props.V_EAST_FPS,
                props.V_DOWN_FPS,
                props.PHI_RAD,
                props.THETA_RAD,
                props.PSI_RAD,
                props.P_RAD_SEC,
                props.Q_RAD_SEC,
                props.R_RAD_SEC,
            )
        )

    def set_wind(self, wind: Wind) -> None:
        fdm = self.fdm
        fdm[props.WIND_NORTH_FPS] = wind.north_mps * props.FT_PER_M
        fdm[props.WIND_EAST_FPS] = wind.east_mps * props.FT_PER_M
        fdm[props.TURBULENCE_TYPE] = 3 if wind.turbulence_severity > 0 else 0
        fdm[props.TURBULENCE_SEVERITY] = wind.turbulence_severity
        fdm[props.TURBULENCE_WIND_AT_20FT_FPS] = wind.turbulence_wind_at_20ft_mps * props.FT_PER_M

    def _spin_up(self) -> None:
        """Bring the rotors to hover speed with the integrators held, so an airborne start
        does not drop while the motors spin up (about 60 ms lag)."""
        fdm = self.fdm
        saved = [fdm[name] for name in props.RATE_INTEGRATORS]
        for name in props.RATE_INTEGRATORS:
            fdm[name] = 0
        fdm.set_dt(CONTROL_DT_S)
        for _ in range(int(SPIN_UP_S * CONTROL_HZ)):
            fdm[props.THROTTLE_CMD_NORM] = SPIN_UP_THROTTLE
            fdm.run()
        for name, value in zip(props.RATE_INTEGRATORS, saved, strict=True):
            fdm[name] = value
        fdm[props.THROTTLE_CMD_NORM] = 0.0
        self._dt_near_ground = False

    def set_motors(self, motors: tuple[float, float, float, float]) -> None:
        """Normalised commands for the FR, AL, FL, AR motors (collective input left at 0)."""
        self._motors = motors

    def step(self) -> VehicleState:
        """Advance one control tick and return the new state."""
        fdm = self.fdm
        set_fr, set_al, set_fl, set_ar = self._set_motor
        fr, al, fl, ar = self._motors
        set_fr(fr)
        set_al(al)
        set_fl(fl)
        set_ar(ar)
        near_ground = self.height_agl_m < GROUND_ZONE_M
        if near_ground != self._dt_near_ground:
            fdm.set_dt(CONTROL_DT_S / GROUND_SUBSTEPS if near_ground else CONTROL_DT_S)
            self._dt_near_ground = near_ground
        if near_ground:
            for _ in range(GROUND_SUBSTEPS):
                fdm.run()
        else:
            fdm.run()
        self.sim_time_s += CONTROL_DT_S
        return self.read_state()

    def read_state(self) -> VehicleState:
        (
            g_lat,
            g_lon,
            g_h_sl,
            g_h_agl,
            g_vn,
            g_ve,
            g_vd,
            g_phi,
            g_theta,
            g_psi,
            g_p,
            g_q,
            g_r,
        ) = self._getters
        lat_deg = g_lat()
        lon_deg = g_lon()
        alt_m = g_h_sl() * M_PER_FT
        # One finiteness test for all three: a NaN or inf anywhere makes the sum non-finite.
        if not math.isfinite(lat_deg + lon_deg + alt_m):
            raise VehicleFaultError("JSBSim state is no longer finite")
        self.lat_deg, self.lon_deg, self.alt_m = lat_deg, lon_deg, alt_m
        self.height_agl_m = height_agl_m = g_h_agl() * M_PER_FT - CG_HEIGHT_M
        s = self.state
        s.north_m, s.east_m, s.down_m = self.frame.ned_from_geodetic(lat_deg, lon_deg, alt_m)
        s.v_north_mps = g_vn() * M_PER_FT
        s.v_east_mps = g_ve() * M_PER_FT
        s.v_down_mps = g_vd() * M_PER_FT
        s.roll_rad = g_phi()
        s.pitch_rad = g_theta()
        s.yaw_rad = g_psi()
        s.roll_rate_rps = g_p()
        s.pitch_rate_rps = g_q()
        s.yaw_rate_rps = g_r()
        s.on_ground = height_agl_m < ON_GROUND_MARGIN_M
        if not math.isfinite(s.roll_rad + s.pitch_rad + s.v_down_mps):
            raise VehicleFaultError("JSBSim state is no longer finite")
        return s
