"""JSBSim property names used by flight_sim, with the unit in each constant's name.

Read and written as ``fdm[NAME]``; the F450 model's flight control adds the ``fcs/cmd*_ext_nd``
inputs (per-motor commands summed after its own mixer).
"""

from __future__ import annotations

# Initial conditions.
IC_LAT_GEOD_DEG = "ic/lat-geod-deg"
IC_LON_GC_DEG = "ic/long-gc-deg"
IC_TERRAIN_ELEVATION_FT = "ic/terrain-elevation-ft"
IC_H_AGL_FT = "ic/h-agl-ft"
IC_PSI_TRUE_DEG = "ic/psi-true-deg"

# Position and attitude.
LAT_GEOD_DEG = "position/lat-geod-deg"
LON_DEG = "position/long-gc-deg"
H_SL_FT = "position/h-sl-ft"
H_AGL_FT = "position/h-agl-ft"
TERRAIN_ELEVATION_ASL_FT = "position/terrain-elevation-asl-ft"
PHI_RAD = "attitude/phi-rad"
THETA_RAD = "attitude/theta-rad"
PSI_RAD = "attitude/psi-rad"

# Velocities: NED in the local frame, body rates about body axes.
V_NORTH_FPS = "velocities/v-north-fps"
V_EAST_FPS = "velocities/v-east-fps"
V_DOWN_FPS = "velocities/v-down-fps"
P_RAD_SEC = "velocities/p-rad_sec"
Q_RAD_SEC = "velocities/q-rad_sec"
R_RAD_SEC = "velocities/r-rad_sec"

# Ground contact (weight on wheels) of the first contact point.
GEAR0_WOW = "gear/unit[0]/WOW"

# Flight control inputs: collective and the per-motor commands (engines 0 FR, 1 AL, 2 FL, 3 AR).
THROTTLE_CMD_NORM = "fcs/throttle-cmd-norm"
MOTOR_FR_EXT_ND = "fcs/cmdFR_ext_nd"
MOTOR_AL_EXT_ND = "fcs/cmdAL_ext_nd"
MOTOR_FL_EXT_ND = "fcs/cmdFL_ext_nd"
MOTOR_AR_EXT_ND = "fcs/cmdAR_ext_nd"
PROPELLER_RPM_0 = "propulsion/engine[0]/propeller-rpm"

# Integrators: 0 holds a state still, used to spin the propellers up before an airborne start.
# Only the rate integrators are held: holding the position ones pins the inertial position while
# the Earth turns underneath (hundreds of metres of longitude in a second).
INTEGRATOR_RATE_ROTATIONAL = "simulation/integrator/rate/rotational"
INTEGRATOR_RATE_TRANSLATIONAL = "simulation/integrator/rate/translational"
INTEGRATOR_POSITION_ROTATIONAL = "simulation/integrator/position/rotational"
INTEGRATOR_POSITION_TRANSLATIONAL = "simulation/integrator/position/translational"
RATE_INTEGRATORS = (INTEGRATOR_RATE_ROTATIONAL, INTEGRATOR_RATE_TRANSLATIONAL)

# Atmosphere: steady wind (NED) and MIL-spec turbulence (type 3), seeded per vehicle.
WIND_NORTH_FPS = "atmosphere/wind-north-fps"
WIND_EAST_FPS = "atmosphere/wind-east-fps"
WIND_DOWN_FPS = "atmosphere/wind-down-fps"
TURBULENCE_TYPE = "atmosphere/turb-type"
TURBULENCE_SEVERITY = "atmosphere/turbulence/milspec/severity"
TURBULENCE_WIND_AT_20FT_FPS = "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"
RANDOM_SEED = "simulation/randomseed"

SIM_TIME_SEC = "simulation/sim-time-sec"

FT_PER_M = 1.0 / 0.3048
M_PER_FT = 0.3048
